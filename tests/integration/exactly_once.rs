//! Exactly-once events across a SIGKILL of the daemon or of the capture (docs/ipc.md, "Exactly
//! once"): `articulate daemon` (state_dir, journal on, short checkpoint interval) + `articulate
//! listen` + `articulate replay` of a generated recording. A run killed at a seeded point
//! (triggered by a count of events the test has seen, never by a sleep) and restarted on the
//! same state must give exactly the events of an uninterrupted run: none lost, none twice.
//!
//! Equality needs the stage's checkpoint to be exact (a restored stage given the same frames
//! decides the same events); a failure names the first differing event.

use articulate::online::EventRecord;
use articulate::synth::{SynthSpec, Synthetic};

use crate::common::{Env, Proc, WATCHDOG, write_csv};

/// Frames of the recording: past the fit (20 s at 60 Hz) with room for events after it.
const N_FRAMES: usize = 6000;

/// The re-send buffer: holds the frames before the first durable checkpoint (the fit), and
/// small enough that the replay is throttled by the daemon's acks, so a kill finds it sending.
const RESEND: &str = "[ipc]\nresend_frames = 2048\n";

fn env(test: &str, state: &std::path::Path) -> Env {
    let daemon = format!(
        "state_dir = \"{}\"\ncheckpoint_interval_s = 0.3\njournal = true\nring_frames = 16384\n\
         workers = 1\nshutdown_linger_s = 1.0",
        state.display()
    );
    Env::new(test, &daemon, RESEND)
}

fn recording(env: &Env) -> std::path::PathBuf {
    let synth = Synthetic::generate(&SynthSpec {
        seed: 11,
        n_frames: N_FRAMES,
        ..SynthSpec::default()
    });
    write_csv(env, "rec.csv", &synth)
}

fn replay(env: &Env, csv: &std::path::Path) -> Proc {
    Proc::replay(env, csv, &["--speed", "0", "--wait-s", "600"])
}

/// Reads the listener's next `n` events (under the watchdog).
fn take_events(listener: &Proc, n: usize, into: &mut Vec<EventRecord>) {
    let rx = listener.stdout.as_ref().expect("stdout captured");
    for _ in 0..n {
        let line = rx
            .recv_timeout(WATCHDOG)
            .unwrap_or_else(|e| panic!("waiting for event {}: {e}", into.len()));
        into.push(serde_json::from_str(&line).unwrap());
    }
}

/// Terminates the daemon and the listener; every event the listener printed, in order.
fn finish(mut daemon: Proc, mut listener: Proc, mut seen: Vec<EventRecord>) -> Vec<EventRecord> {
    daemon.terminate();
    listener.terminate();
    for l in listener.stdout_lines() {
        seen.push(serde_json::from_str(&l).unwrap());
    }
    seen
}

fn assert_replay_done(replay: &mut Proc) {
    let status = replay.wait_exit();
    assert!(
        status.success(),
        "replay: {status}: {}",
        replay.stderr_seen.join("\n")
    );
}

/// What must be equal across runs: everything but the publish time, with capture times taken
/// relative to the run's first event (each replay process has its own clock origin) when
/// `with_times`, left out otherwise.
fn comparable(events: &[EventRecord], with_times: bool) -> Vec<EventRecord> {
    let origin = events.first().map_or(0, |e| e.start_ns);
    events
        .iter()
        .map(|e| {
            let mut e = e.clone();
            e.publish_ns = None;
            if with_times {
                e.start_ns = e.start_ns.wrapping_sub(origin);
                e.end_ns = e.end_ns.wrapping_sub(origin);
            } else {
                (e.start_ns, e.end_ns) = (0, 0);
            }
            e
        })
        .collect()
}

/// Asserts `got` is `want` exactly: numbers 0.. once each, then field by field, naming the
/// first difference.
fn assert_same_events(want: &[EventRecord], got: &[EventRecord], with_times: bool, what: &str) {
    let numbers: Vec<u64> = got.iter().map(|e| e.event.unwrap()).collect();
    let mut sorted = numbers.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(
        sorted.len(),
        numbers.len(),
        "{what}: events published twice: {numbers:?}"
    );
    let (want, got) = (comparable(want, with_times), comparable(got, with_times));
    if let Some(i) = (0..want.len().max(got.len())).find(|&i| want.get(i) != got.get(i)) {
        panic!(
            "{what}: {} events, expected {}; first difference at event {i}:\nexpected {:?}\n     got {:?}",
            got.len(),
            want.len(),
            want.get(i),
            got.get(i)
        );
    }
}

/// The events a run publishes while frames still arrive: those decided before the last frame
/// (the rest come when the stage is finished at shutdown, so a kill cannot wait for them).
fn live_events(events: &[EventRecord]) -> usize {
    let last = N_FRAMES as u64 - 1;
    events
        .iter()
        .filter(|e| e.decided_frame.is_some_and(|f| f < last))
        .count()
}

/// A seeded point in 1..n.
fn kill_point(seed: u64, n: usize) -> usize {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    1 + (x as usize) % (n - 1).max(1)
}

/// The events of one uninterrupted run.
fn reference(test: &str) -> Vec<EventRecord> {
    let state = tempfile::tempdir().unwrap();
    let env = env(test, state.path());
    let csv = recording(&env);
    let daemon = Proc::daemon(&env);
    let listener = Proc::listen(&env);
    let mut r = replay(&env, &csv);
    assert_replay_done(&mut r);
    let events = finish(daemon, listener, Vec::new());
    assert!(
        live_events(&events) >= 4,
        "{} events in the reference run, {} while frames arrived",
        events.len(),
        live_events(&events)
    );
    events
}

#[test]
fn a_daemon_killed_mid_stream_and_restarted_publishes_every_event_exactly_once() {
    let want = reference("exactly-once-ref-daemon");
    for seed in [1, 2, 3] {
        let state = tempfile::tempdir().unwrap();
        let env = env("exactly-once-daemon", state.path());
        let csv = recording(&env);
        let mut daemon = Proc::daemon(&env);
        let listener = Proc::listen(&env);
        let mut r = replay(&env, &csv);
        let k = kill_point(seed, live_events(&want));
        let mut seen = Vec::new();
        take_events(&listener, k, &mut seen);
        daemon.signal(libc::SIGKILL);
        let _ = daemon.wait_exit();
        let daemon = Proc::daemon(&env);
        assert_replay_done(&mut r);
        let got = finish(daemon, listener, seen);
        assert_same_events(
            &want,
            &got,
            true,
            &format!("seed {seed}, killed after {k} events"),
        );
    }
}

#[test]
fn a_replay_killed_mid_stream_and_restarted_continues_where_the_daemon_is() {
    let want = reference("exactly-once-ref-replay");
    for seed in [4, 5] {
        let state = tempfile::tempdir().unwrap();
        let env = env("exactly-once-replay", state.path());
        let csv = recording(&env);
        let daemon = Proc::daemon(&env);
        let listener = Proc::listen(&env);
        let mut r = replay(&env, &csv);
        let k = kill_point(seed, live_events(&want));
        let mut seen = Vec::new();
        take_events(&listener, k, &mut seen);
        r.signal(libc::SIGKILL);
        let _ = r.wait_exit();
        let mut again = replay(&env, &csv);
        assert_replay_done(&mut again);
        let got = finish(daemon, listener, seen);
        assert_same_events(
            &want,
            &got,
            false,
            &format!("seed {seed}, killed after {k} events"),
        );
    }
}
