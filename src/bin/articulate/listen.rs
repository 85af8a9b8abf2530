//! `articulate listen [--json]`.

use std::cell::Cell;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use articulate::config::Config;
use articulate::ipc::UnitMotionEvent;
use articulate::ipc::ports::{self, EventSubscriber, Svc};
use iceoryx2::prelude::*;

use crate::out::Out;

/// Subscribes to unit-motion events and prints them until SIGINT/SIGTERM.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print JSON Lines (the event format of docs/ipc.md) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Exit after this many events (0 = run until a signal).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
    /// Configuration file (for `[ipc] events_service` and `[keywords] frame_rate_hz`).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// One event as a line of text.
pub fn describe(e: &UnitMotionEvent, frame_rate_hz: f64) -> String {
    let letters: Vec<String> = e.letters().iter().map(u32::to_string).collect();
    format!(
        "stream {} keyword {:>3} [{}] frames {}..{} ({:.2} s)",
        e.stream_id(),
        e.keyword_id(),
        letters.join(" "),
        e.start_frame(),
        e.end_frame(),
        (e.end_frame() - e.start_frame()) as f64 / frame_rate_hz
    )
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let node = ports::node(&format!("articulate-listen-{}", std::process::id()))?;
    let sub = EventSubscriber::new(&node, &config.ipc.events_service)?;
    let waitset = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create a waitset: {e:?}"))?;
    let guard = waitset
        .attach_notification(sub.listener())
        .map_err(|e| anyhow::anyhow!("cannot attach the events listener: {e:?}"))?;
    eprintln!("listening on {}", config.ipc.events_service);
    let mut out = Out::default();
    let n = Cell::new(0u64);
    // Printing ends at a write error, or quietly when the reader closed standard output.
    let failure = Cell::new(None);
    let stopped = Cell::new(false);
    let ended = || stopped.get() || (args.count > 0 && n.get() >= args.count);
    let rate = config.keywords.frame_rate_hz;
    let mut handle = |e: &UnitMotionEvent| {
        if ended() {
            return;
        }
        let line = if args.json {
            e.to_json()
        } else {
            describe(e, rate)
        };
        match out.line(&line) {
            Ok(true) => n.set(n.get() + 1),
            Ok(false) => stopped.set(true),
            Err(err) => {
                failure.set(Some(err));
                stopped.set(true);
            }
        }
    };
    let result = waitset.wait_and_process(|id| {
        if id.has_event_from(&guard)
            && let Err(e) = sub.drain(&mut handle)
        {
            eprintln!("error: {e}");
            return CallbackProgression::Stop;
        }
        if ended() {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    // Events already delivered when the signal came are still printed.
    sub.drain(&mut handle)?;
    if let Some(e) = failure.take() {
        return Err(e).context("cannot write events to standard output");
    }
    result.map_err(|e| anyhow::anyhow!("waiting for events failed: {e:?}"))?;
    Ok(ExitCode::SUCCESS)
}
