//! `articulate replay FILE [--file-rate HZ] [--speed X] [--stream N]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::config::Config;
use articulate::frame::{FrameIndex, Recording, frame_index};
use articulate::ipc::ports::{self, FramePublisher};
use articulate::ipc::{Frame, monotonic_ns};

use crate::bounds;
use crate::input_args::InputArgs;

/// Publishes a recording's frames to the daemon as a capture process would.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording (CSV: one frame per row; BVH; AMC with its ASF).
    pub file: PathBuf,
    /// Frame rate in Hz of a file that states none (CSV); BVH/AMC carry their own (capture
    /// timestamps advance by 1/rate per frame; `--rate` overrides either), in [0.001, 100000].
    #[arg(long, default_value_t = 60.0, value_parser = bounds::rate_hz)]
    pub file_rate: f64,
    /// Publish at this multiple of the file's rate (0 = as fast as the daemon accepts; else in
    /// [0.001, 1000]).
    #[arg(long, default_value_t = 1.0, value_parser = bounds::speed)]
    pub speed: f64,
    /// Stream id of the frames.
    #[arg(long, default_value_t = 0)]
    pub stream: u32,
    /// Sequence number of the first row (a restarted capture continues its numbering).
    #[arg(long, default_value_t = 0)]
    pub first_sequence: FrameIndex,
    /// Configuration file (for `[ipc] frames_service`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds to wait for a daemon to subscribe before sending (0 = send at once; at most
    /// 86400).
    #[arg(long, default_value_t = 30.0, value_parser = bounds::seconds)]
    pub wait_s: f64,
    /// Keep the publisher open this many seconds after the last frame so the daemon takes every
    /// frame (at most 60).
    #[arg(long, default_value_t = 0.5, value_parser = bounds::linger_seconds)]
    pub linger_s: f64,
    /// How input files become frames.
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let rec = Recording::read_with(&args.file, &args.input.read_options(&config.input))?;
    let file_rate = rec.frame_rate_hz.unwrap_or(args.file_rate);
    if rec.n_dims > articulate::ipc::MAX_VALUES {
        bail!(
            "{} has {} channels, a frame holds at most {}",
            args.file.display(),
            rec.n_dims,
            articulate::ipc::MAX_VALUES
        );
    }
    if args
        .first_sequence
        .checked_add(frame_index(rec.n_frames()))
        .is_none()
    {
        bail!(
            "--first-sequence {}: the recording's {} frames would number past 2^64 - 1",
            args.first_sequence,
            rec.n_frames()
        );
    }
    let node = ports::node(&format!("articulate-replay-{}", std::process::id()))?;
    let publisher = FramePublisher::new(&node, &config.ipc.frames_service)?;
    let waited = Instant::now();
    while publisher.n_subscribers() == 0 && waited.elapsed().as_secs_f64() < args.wait_s {
        if node.wait(Duration::from_millis(5)).is_err() {
            return Ok(ExitCode::SUCCESS);
        }
    }
    if args.wait_s > 0.0 && publisher.n_subscribers() == 0 {
        bail!(
            "no daemon subscribed to {} within {} s",
            config.ipc.frames_service,
            args.wait_s
        );
    }
    let period_ns = 1e9 / file_rate;
    let t0_ns = monotonic_ns();
    let start = Instant::now();
    let mut values = vec![0f32; rec.n_dims];
    let mut sent = 0u64;
    for t in 0..rec.n_frames() {
        if args.speed > 0.0 {
            let due = Duration::from_secs_f64(t as f64 / (file_rate * args.speed));
            let now = start.elapsed();
            if due > now && node.wait(due - now).is_err() {
                break; // SIGINT/SIGTERM
            }
        } else if t % 64 == 0 && node.wait(Duration::ZERO).is_err() {
            break;
        }
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        let seq = args.first_sequence + frame_index(t);
        let frame = Frame::new(
            args.stream,
            seq,
            // `as` saturates: a capture time past 2^64 ns (584 years) stays at its maximum.
            t0_ns.saturating_add((t as f64 * period_ns) as u64),
            &values,
        )?;
        if !publisher
            .send_delivered(&node, &frame, Duration::from_secs_f64(args.wait_s.max(1.0)))
            .with_context(|| format!("sending frame {seq}"))?
        {
            break; // SIGINT/SIGTERM
        }
        sent += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    if args.linger_s > 0.0 {
        let _ = node.wait(Duration::from_secs_f64(args.linger_s));
    }
    println!(
        "sent {sent} frames of {} in {secs:.2} s ({:.0} frames/s)",
        args.file.display(),
        sent as f64 / secs.max(1e-9)
    );
    Ok(ExitCode::SUCCESS)
}
