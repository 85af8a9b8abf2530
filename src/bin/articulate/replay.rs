//! `articulate replay FILE [--file-rate HZ] [--speed X] [--stream N]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::config::Config;
use articulate::frame::{FrameIndex, Recording, frame_index};
use articulate::ipc::capture::{ReliablePublisher, WaitOutcome};
use articulate::ipc::ports;
use articulate::ipc::{FRAME_CHECKPOINT, Frame, monotonic_ns};

use crate::bounds;
use crate::input_args::InputArgs;
use crate::out::Out;

/// Publishes a recording's frames to the daemon as a reliable capture process would: frames
/// are kept until acknowledged and re-sent after a daemon restart; restarted on the same file,
/// it continues where the daemon is (docs/ipc.md, "Exactly once").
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
    /// Seconds to wait for a daemon to subscribe before sending, for room in the re-send
    /// buffer, and at the end for the daemon to acknowledge the last frame (exit 2 if it does
    /// not; 0 = send at once and wait for nothing; at most 86400).
    #[arg(long, default_value_t = 30.0, value_parser = bounds::seconds)]
    pub wait_s: f64,
    /// With --wait-s 0: keep the publisher open this many seconds after the last frame so the
    /// daemon takes every frame (at most 60).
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
    let mut publisher =
        ReliablePublisher::new(&node, &config.ipc.frames_service, config.ipc.resend_frames)?;
    let waited = Instant::now();
    while publisher.port().n_subscribers() == 0 && waited.elapsed().as_secs_f64() < args.wait_s {
        if node.wait(Duration::from_millis(5)).is_err() {
            return Ok(ExitCode::SUCCESS);
        }
    }
    if args.wait_s > 0.0 && publisher.port().n_subscribers() == 0 {
        bail!(
            "no daemon subscribed to {} within {} s",
            config.ipc.frames_service,
            args.wait_s
        );
    }
    let wait = Duration::from_secs_f64(args.wait_s.max(1.0));
    let period_ns = 1e9 / file_rate;
    let t0_ns = monotonic_ns();
    let start = Instant::now();
    let mut values = vec![0f32; rec.n_dims];
    let (mut sent, mut skipped) = (0u64, 0u64);
    let n_frames = rec.n_frames();
    let last_seq = args.first_sequence + frame_index(n_frames.saturating_sub(1));
    let mut t = 0;
    let mut interrupted = false;
    while t < n_frames {
        let seq = args.first_sequence + frame_index(t);
        // A daemon that already holds the stream past this row (this replay was restarted)
        // says where to continue.
        if let Some(next) = publisher.resume_point(args.stream)
            && next > seq
        {
            let rows = usize::try_from(next - args.first_sequence).unwrap_or(usize::MAX);
            let to = rows.min(n_frames);
            skipped += (to - t) as u64;
            t = to;
            continue;
        }
        if args.speed > 0.0 {
            let due = Duration::from_secs_f64(t as f64 / (file_rate * args.speed));
            let now = start.elapsed();
            if due > now && node.wait(due - now).is_err() {
                interrupted = true;
                break; // SIGINT/SIGTERM
            }
        } else if t % 64 == 0 && node.wait(Duration::ZERO).is_err() {
            interrupted = true;
            break;
        }
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        // The last frame asks the daemon to make the stream durable at once.
        let flags = if t + 1 == n_frames {
            FRAME_CHECKPOINT
        } else {
            0
        };
        let frame = Frame::with_flags(
            args.stream,
            seq,
            // `as` saturates: a capture time past 2^64 ns (584 years) stays at its maximum.
            t0_ns.saturating_add((t as f64 * period_ns) as u64),
            &values,
            flags,
        )?;
        match publisher
            .wait_for_room(&node, args.stream, wait)
            .with_context(|| format!("sending frame {seq}"))?
        {
            WaitOutcome::Done => {}
            WaitOutcome::Interrupted => {
                interrupted = true;
                break;
            }
            WaitOutcome::TimedOut => bail!(
                "no daemon acknowledged frames of stream {} within {} s (frame {seq} waits for \
                 room among {} unacknowledged)",
                args.stream,
                wait.as_secs_f64(),
                config.ipc.resend_frames
            ),
        }
        publisher
            .send(&node, &frame)
            .with_context(|| format!("sending frame {seq}"))?;
        sent += 1;
        t += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    // A reader that closed standard output ends the report, not the delivery: the frames
    // sent are still waited for.
    let mut out = Out::default();
    out.line(&format!(
        "sent {sent} frames of {} in {secs:.2} s ({:.0} frames/s), undelivered {} so far",
        args.file.display(),
        sent as f64 / secs.max(1e-9),
        publisher.stats().undelivered
    ))
    .context("cannot write to standard output")?;
    if interrupted || n_frames == 0 {
        return Ok(ExitCode::SUCCESS);
    }
    if args.wait_s == 0.0 {
        if args.linger_s > 0.0 {
            let _ = node.wait(Duration::from_secs_f64(args.linger_s));
        }
        return Ok(ExitCode::SUCCESS);
    }
    match publisher.wait_acknowledged(
        &node,
        args.stream,
        last_seq,
        Duration::from_secs_f64(args.wait_s),
    )? {
        WaitOutcome::Done => {}
        WaitOutcome::Interrupted => return Ok(ExitCode::SUCCESS),
        WaitOutcome::TimedOut => bail!(
            "no daemon acknowledged frame {last_seq} of stream {} within {} s",
            args.stream,
            args.wait_s
        ),
    }
    if publisher.failed(args.stream) {
        bail!(
            "the daemon failed stream {} (see its log): it discarded the stream's frames",
            args.stream
        );
    }
    let stats = publisher.stats();
    let durable = publisher
        .durable(args.stream)
        .is_some_and(|d| d >= last_seq);
    out.line(&format!(
        "acknowledged {} frames up to frame {last_seq} ({}); skipped {skipped} the daemon had, \
         re-sent {}, lost {}, undelivered {}",
        n_frames as u64 - stats.lost.min(n_frames as u64),
        if durable {
            "durable"
        } else {
            "processed, not yet durable: the stage had nothing to checkpoint"
        },
        stats.resent,
        stats.lost,
        stats.undelivered
    ))
    .context("cannot write to standard output")?;
    Ok(ExitCode::SUCCESS)
}
