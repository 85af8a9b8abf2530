//! A capture process publishing frames to the daemon with the library API.
//!
//! `cargo run --example live_capture -- [SECONDS]` (default 60): publishes 20 joint channels at 60 Hz on
//! stream 0 (a slow sine sweep standing in for a mocap driver) until SECONDS pass or Ctrl-C.
//! Start `articulate daemon` first; its model starts on a stream once `[window] fit_s` seconds
//! of frames (20 s by default) have arrived.

use std::time::{Duration, Instant};

use articulate::config::IpcConfig;
use articulate::ipc::ports::{self, FramePublisher};
use articulate::ipc::{Frame, monotonic_ns};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seconds: f64 = std::env::args().nth(1).map_or(Ok(60.0), |s| s.parse())?;
    let node = ports::node("live-capture")?;
    let publisher = FramePublisher::new(&node, &IpcConfig::default().frames_service)?;
    let period = Duration::from_secs_f64(1.0 / 60.0);
    let start = Instant::now();
    let mut values = [0f32; 20];
    for seq in 0u64.. {
        let t = seq as f64 * period.as_secs_f64();
        if t > seconds {
            break;
        }
        for (j, v) in values.iter_mut().enumerate() {
            *v = (t * (0.5 + 0.1 * j as f64)).sin() as f32;
        }
        let frame = Frame::new(0, seq, monotonic_ns(), &values)?;
        if !publisher.send_delivered(&node, &frame, Duration::from_secs(5))? {
            break; // Ctrl-C
        }
        // Sleep until the next frame is due; node.wait also ends on SIGINT/SIGTERM.
        let due = period * (seq as u32 + 1);
        if node.wait(due.saturating_sub(start.elapsed())).is_err() {
            break;
        }
    }
    Ok(())
}
