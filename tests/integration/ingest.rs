use articulate::ipc::Frame;
use articulate::ipc::ports::{self, FramePublisher};
use articulate::synth::SynthSpec;

use crate::common::{Env, Proc, node_of_pid_exists, received_once, sent_frames, synthetic_csv};

fn publisher(env: &Env, name: &str) -> (iceoryx2::node::Node<ports::Svc>, FramePublisher) {
    let node = ports::node(name).unwrap();
    let publisher = FramePublisher::new(&node, &env.frames).unwrap();
    assert!(publisher.n_subscribers() >= 1, "the daemon is ready");
    (node, publisher)
}

fn frame(seq: u64, values: &[f32]) -> Frame {
    Frame::new(0, seq, 1_000 * seq, values).unwrap()
}

#[test]
fn bad_frames_are_rejected_and_counted_while_the_daemon_keeps_running() {
    let env = Env::new("bad-frames", "workers = 1", "");
    let mut daemon = Proc::daemon(&env);
    let (node, publisher) = publisher(&env, "it-bad-frames");
    let good = [0.5f32; 8];
    let mut seq = 0;
    let timeout = std::time::Duration::from_secs(60);
    let send = |values: &[f32], seq: u64| {
        assert!(
            publisher
                .send_delivered(&node, &frame(seq, values), timeout)
                .unwrap()
        )
    };
    for _ in 0..10 {
        send(&good, seq);
        seq += 1;
    }
    let mut nan = good;
    nan[3] = f32::NAN;
    send(&nan, seq); // rejected: NaN
    seq += 1;
    let mut inf = good;
    inf[0] = f32::NEG_INFINITY;
    send(&inf, seq); // rejected: inf
    seq += 1;
    send(&[0.5; 9], seq); // rejected: 9 values, the stream has 8
    seq += 1;
    send(&good, seq - 5); // rejected: backwards (the last accepted is 9)
    send(&good, 9); // rejected: repeats the last accepted sequence number
    for _ in 0..10 {
        send(&good, seq);
        seq += 1;
    }
    // The daemon is still running: it sees the next good frame's stream too.
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit().success());
    let stats = env.final_stats();
    let s = &stats.streams[0];
    assert_eq!(s.received, 25);
    assert_eq!(s.accepted, 20);
    assert_eq!(s.processed, 20);
    assert_eq!(s.rejected["non_finite"], 2);
    assert_eq!(s.rejected["width"], 1);
    assert_eq!(s.rejected["backwards"], 2);
    // One warning per reason per interval, not one per frame.
    assert_eq!(daemon.stderr_count("frame rejected"), 3);
    assert_eq!(daemon.stderr_count("reason=\"backwards\""), 1);
}

#[test]
fn every_frame_sent_by_replay_is_received_accepted_and_processed() {
    // A ring that holds the whole recording: the model may lag behind a replay at full speed.
    let env = Env::new("every-frame", "ring_frames = 20000", "");
    let (csv, n) = synthetic_csv(&env, &SynthSpec::default());
    let mut daemon = Proc::daemon(&env);
    let mut replay = Proc::replay(&env, &csv, &["--speed", "0"]);
    assert!(replay.wait_exit().success());
    let sent = sent_frames(&replay.stdout_lines());
    assert_eq!(sent, n as u64);
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit().success());
    let s = &env.final_stats().streams[0];
    assert_eq!(
        (received_once(s), s.accepted, s.processed, s.dropped),
        (sent, sent, sent, 0),
        "{s:?}"
    );
}

#[test]
fn a_sigkilled_publisher_restarted_continues_the_stream() {
    let env = Env::new("publisher-kill", "ring_frames = 20000", "");
    let (csv, _) = synthetic_csv(&env, &SynthSpec::default());
    let mut daemon = Proc::daemon(&env);
    let config = env.config.to_str().unwrap();
    let csv = csv.to_str().unwrap();
    let mut first = Proc::spawn(&["replay", csv, "--speed", "1", "--config", config], false);
    // The daemon has the stream: the publisher is mid-recording when it is killed.
    daemon.wait_stderr("new stream");
    first.signal(libc::SIGKILL);
    assert!(!first.wait_exit().success());
    // The restarted capture continues the numbering.
    let mut second = Proc::spawn(
        &[
            "replay",
            csv,
            "--speed",
            "0",
            "--first-sequence",
            "1000000",
            "--config",
            config,
        ],
        true,
    );
    assert!(
        second.wait_exit().success(),
        "{}",
        second.stderr_seen.join("\n")
    );
    let sent = sent_frames(&second.stdout_lines());
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit().success());
    let s = &env.final_stats().streams[0];
    assert!(
        received_once(s) > sent,
        "frames of both publishers: {}",
        s.received
    );
    assert_eq!(s.accepted, received_once(s));
    assert_eq!(s.processed, received_once(s));
    assert_eq!(
        s.rejected.values().sum::<u64>(),
        s.received - received_once(s)
    );
    assert_eq!(daemon.stderr_count("ERROR"), 0);
}

#[test]
fn sigterm_exits_cleanly_and_releases_the_daemons_iceoryx2_resources() {
    let env = Env::new("sigterm", "", "");
    let mut daemon = Proc::daemon(&env);
    let pid = daemon.child.id();
    assert!(node_of_pid_exists(pid));
    daemon.signal(libc::SIGTERM);
    let status = daemon.wait_exit();
    assert!(status.success(), "{status:?}");
    assert!(daemon.stderr_count("daemon stopped cleanly") == 1);
    assert!(!node_of_pid_exists(pid), "the daemon's node is gone");
    // The final stats were written.
    assert!(env.final_stats().streams.is_empty());
}

#[test]
fn sigint_also_shuts_down_cleanly() {
    let env = Env::new("sigint", "", "");
    let mut daemon = Proc::daemon(&env);
    daemon.signal(libc::SIGINT);
    assert!(daemon.wait_exit().success());
    assert_eq!(daemon.stderr_count("daemon stopped cleanly"), 1);
}

#[test]
fn a_full_ring_drops_the_oldest_frames_and_counts_them() {
    // A ring of 64 frames behind a replay at full speed: whatever the model keeps up with,
    // every accepted frame is either processed or counted as dropped, never silently lost.
    let env = Env::new("overflow", "ring_frames = 64", "");
    let (csv, n) = synthetic_csv(&env, &SynthSpec::default());
    let mut daemon = Proc::daemon(&env);
    let mut replay = Proc::replay(&env, &csv, &["--speed", "0"]);
    assert!(replay.wait_exit().success());
    assert_eq!(sent_frames(&replay.stdout_lines()), n as u64);
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit().success());
    let s = &env.final_stats().streams[0];
    assert_eq!((received_once(s), s.accepted), (n as u64, n as u64));
    assert_eq!(s.processed + s.dropped, s.accepted);
}

/// Each thread of process `pid`: its name and its scheduling policy (`/proc`'s stat field 41;
/// 0 is the default policy, 3 `SCHED_BATCH`).
fn thread_policies(pid: u32) -> Vec<(String, u32)> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = task.unwrap().path();
        let name = std::fs::read_to_string(dir.join("comm")).unwrap();
        let stat = std::fs::read_to_string(dir.join("stat")).unwrap();
        // The fields after the name's closing parenthesis start at field 3.
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        let policy = after.split(' ').nth(41 - 3).unwrap().parse().unwrap();
        out.push((name.trim().to_string(), policy));
    }
    out.sort();
    out
}

/// The model workers run under the batch scheduling policy, so that a frame's arrival wakes
/// the ingest thread at once rather than after a worker's time slice; every other thread
/// (ingest, the publisher) keeps the default policy. `batch_workers = false` leaves the
/// workers on the default too.
#[test]
fn the_workers_run_under_the_batch_policy_and_the_other_threads_do_not() {
    for (extra, worker_policy) in [
        ("workers = 2", 3),
        ("workers = 2\nbatch_workers = false", 0),
    ] {
        let env = Env::new("batch-policy", extra, "");
        let mut daemon = Proc::daemon(&env);
        let policies = thread_policies(daemon.child.id());
        daemon.terminate();
        let (workers, others): (Vec<_>, Vec<_>) = policies
            .iter()
            .partition(|(name, _)| name.starts_with("worker-"));
        assert_eq!(workers.len(), 2, "{extra}: {policies:?}");
        assert!(
            workers.iter().all(|&&(_, p)| p == worker_policy),
            "{extra}: {policies:?}"
        );
        assert!(
            others.len() >= 2 && others.iter().all(|&&(_, p)| p == 0),
            "{extra}: {policies:?}"
        );
    }
}

/// A capture the daemon's subscriber cannot connect to when it starts (its publisher's data
/// segment is moved out of /dev/shm, as if its creator had not finished it in time) is
/// reported, counted, and connected by a new subscriber once it can be: its frames arrive.
/// Without the reconnect the daemon would never read them (iceoryx2 retries a failed
/// connection only when the set of publishers changes).
#[test]
fn a_publisher_that_could_not_be_connected_is_connected_later() {
    let env = Env::new("unconnected", "workers = 1", "");
    let node = ports::node("it-unconnected").unwrap();
    let publisher = FramePublisher::new(&node, &env.frames).unwrap();
    let suffix = format!("_{}.data", publisher.port_id());
    let segment = std::fs::read_dir("/dev/shm")
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(&suffix))
        .unwrap_or_else(|| panic!("no /dev/shm file ends with {suffix}"));
    let hidden = segment.with_extension("hidden");
    std::fs::rename(&segment, &hidden).unwrap();
    // The subscriber is made (and its connections tried) before the daemon says it is ready.
    let mut daemon = Proc::daemon(&env);
    assert_eq!(
        daemon.stderr_count("could not connect to a frames publisher"),
        1
    );
    std::fs::rename(&hidden, &segment).unwrap();
    daemon.wait_stderr("the frames subscriber reconnected to every publisher");
    let timeout = std::time::Duration::from_secs(60);
    for seq in 0..10 {
        assert!(
            publisher
                .send_delivered(&node, &frame(seq, &[0.5; 8]), timeout)
                .unwrap()
        );
    }
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit().success());
    let stats = env.final_stats();
    assert!(stats.publisher_connection_failures >= 1);
    assert_eq!(stats.streams.len(), 1);
    assert_eq!(stats.streams[0].accepted, 10);
}
