//! `replay` and `listen` writing into a pipe whose reader has gone (`articulate replay ... |
//! head -1`): they end quietly (exit 0, no panic, no error line), and a replay still delivers
//! every frame. The pipe's read end is closed before the child starts, so its first write
//! fails with EPIPE every time, not by a race with a reader.

use std::path::PathBuf;
use std::process::Stdio;

use articulate::synth::{SynthSpec, Synthetic};

use crate::common::{Env, Proc, write_csv};

const DEMO_CONFIG: &str = include_str!("../../examples/data/demo.toml");

/// The write end of a pipe whose read end is already closed.
fn closed_pipe() -> Stdio {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    Stdio::from(writer)
}

fn assert_quiet_success(p: &mut Proc, what: &str) {
    let status = p.wait_exit();
    let stderr = p.stderr_seen.join("\n");
    assert!(status.success(), "{what}: {status}\n{stderr}");
    assert!(
        !stderr.contains("panicked") && !stderr.contains("error"),
        "{what}: {stderr}"
    );
}

/// A daemon with the demo's ring, and the default synthetic recording as a CSV file.
fn daemon_and_recording(test: &str) -> (Env, Proc, PathBuf, u64) {
    let env = Env::new(test, "", DEMO_CONFIG);
    let synth = Synthetic::generate(&SynthSpec::default());
    let csv = write_csv(&env, "rec.csv", &synth);
    let daemon = Proc::daemon(&env);
    (env, daemon, csv, synth.recording.n_frames() as u64)
}

#[test]
fn replay_into_a_closed_pipe_ends_quietly_and_delivers_every_frame() {
    let (env, mut daemon, csv, n) = daemon_and_recording("closed-stdout-replay");
    let config = env.config.to_str().unwrap();
    let args = [
        "replay",
        csv.to_str().unwrap(),
        "--config",
        config,
        "--speed",
        "0",
    ];
    let mut replay = Proc::spawn_io(&args, closed_pipe(), &[]);
    assert_quiet_success(&mut replay, "replay");
    daemon.terminate();
    let s = &env.final_stats().streams[0];
    assert_eq!((s.accepted, s.processed, s.lost), (n, n, 0), "{s:?}");
}

#[test]
fn listen_into_a_closed_pipe_ends_at_its_first_event() {
    let (env, mut daemon, csv, _) = daemon_and_recording("closed-stdout-listen");
    let config = env.config.to_str().unwrap();
    for json in [false, true] {
        let mut args = vec!["listen", "--config", config];
        if json {
            args.push("--json");
        }
        let mut listen = Proc::spawn_io(&args, closed_pipe(), &[]);
        listen.wait_stderr("listening on");
        // Each pass a stream of its own, so each listener sees new events.
        let stream = if json { "1" } else { "0" };
        let mut replay = Proc::replay(&env, &csv, &["--speed", "0", "--stream", stream]);
        assert!(replay.wait_exit().success(), "{:?}", replay.stderr_seen);
        // Without a reader, listen has nothing to do: it stops at its first event (before,
        // it went on until a signal).
        assert_quiet_success(&mut listen, "listen");
    }
    daemon.terminate();
    assert!(env.final_stats().events_published > 0);
}
