//! A capture process publishing frames to the daemon with the library API.
//!
//! `cargo run --example live_capture -- [SECONDS]` (default 60): publishes 20 joint channels at 60 Hz on
//! stream 0 (a slow sine sweep standing in for a mocap driver) until SECONDS pass or Ctrl-C.
//! Frames go through the reliable publisher: each is kept until the daemon acknowledges it and
//! sent again to a daemon that asks (one started late or restarted; docs/ipc.md, "Exactly
//! once"). The daemon's model starts on a stream once `[window] fit_s` seconds of frames (20 s
//! by default) have arrived.

use std::time::{Duration, Instant};

use articulate::config::IpcConfig;
use articulate::ipc::capture::{ReliablePublisher, WaitOutcome};
use articulate::ipc::ports;
use articulate::ipc::{Frame, monotonic_ns};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seconds: f64 = std::env::args().nth(1).map_or(Ok(60.0), |s| s.parse())?;
    let node = ports::node("live-capture")?;
    let ipc = IpcConfig::default();
    let mut publisher = ReliablePublisher::new(&node, &ipc.frames_service, ipc.resend_frames)?;
    let period = Duration::from_secs_f64(1.0 / 60.0);
    let start = Instant::now();
    let mut values = [0f32; 20];
    let mut last = None;
    for seq in 0u64.. {
        let t = seq as f64 * period.as_secs_f64();
        if t > seconds {
            break;
        }
        for (j, v) in values.iter_mut().enumerate() {
            *v = (t * (0.5 + 0.1 * j as f64)).sin() as f32;
        }
        let frame = Frame::new(0, seq, monotonic_ns(), &values)?;
        // Never blocks for long: with no daemon the frame stays buffered for the next one.
        publisher.send(&node, &frame)?;
        last = Some(seq);
        // Sleep until the next frame is due; node.wait also ends on SIGINT/SIGTERM.
        let due = period * (seq as u32 + 1);
        if node.wait(due.saturating_sub(start.elapsed())).is_err() {
            break;
        }
    }
    if let Some(last) = last {
        match publisher.wait_acknowledged(&node, 0, last, Duration::from_secs(5))? {
            WaitOutcome::Done => eprintln!("the daemon acknowledged every frame up to {last}"),
            _ => eprintln!("no daemon acknowledged frame {last} within 5 s"),
        }
    }
    Ok(())
}
