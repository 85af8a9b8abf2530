use std::collections::BTreeMap;

use articulate::ipc::Frame;
use articulate::ipc::ports::{self, FramePublisher};
use articulate::online::EventRecord;
use articulate::synth::{SynthSpec, Synthetic};

use crate::common::{
    Env, Proc, csv_part, received_once, replay_undelivered, sent_frames, write_csv,
};

/// A ring that holds a whole recording (no drop may make the result depend on timing).
const RING: &str = "ring_frames = 16384";

/// `replay CSV --stream N` as fast as the daemon takes frames; the frames sent.
fn replay_stream(env: &Env, csv: &std::path::Path, stream: u32) -> u64 {
    replay_stream_from(env, csv, stream, 0)
}

/// [`replay_stream`] with the rows numbered from `first` (a stream's numbering goes on across
/// its lives).
fn replay_stream_from(env: &Env, csv: &std::path::Path, stream: u32, first: u64) -> u64 {
    let (id, first) = (stream.to_string(), first.to_string());
    let args = ["--speed", "0", "--stream", &id, "--first-sequence", &first];
    let mut r = Proc::replay(env, csv, &args);
    let status = r.wait_exit();
    assert!(status.success(), "{status}: {}", r.stderr_seen.join("\n"));
    sent_frames(&r.stdout_lines())
}

/// `replay CSV --stream N [--first-sequence F]` of a stream the daemon failed: every frame is
/// sent, and replay exits 2 saying the daemon discarded them. Returns how many frames it sent,
/// and how many of them no daemon took (held back past the bounded publisher's limit on a
/// loaded machine; a failed stream's frames are not sent again).
fn replay_failed_stream(env: &Env, csv: &std::path::Path, stream: u32, first: u64) -> (u64, u64) {
    let (id, first) = (stream.to_string(), first.to_string());
    let args = ["--speed", "0", "--stream", &id, "--first-sequence", &first];
    let mut r = Proc::replay(env, csv, &args);
    let status = r.wait_exit();
    assert_eq!(status.code(), Some(2), "{}", r.stderr_seen.join("\n"));
    let said = format!("error: the daemon failed stream {stream}");
    assert!(
        r.stderr_seen.iter().any(|l| l.starts_with(&said)),
        "{}",
        r.stderr_seen.join("\n")
    );
    let lines = r.stdout_lines();
    (sent_frames(&lines), replay_undelivered(&lines))
}

/// The seeded recording of these tests: `n_frames` of `SynthSpec::default()`.
fn recording(n_frames: usize) -> Synthetic {
    Synthetic::generate(&SynthSpec {
        seed: 7,
        n_frames,
        ..SynthSpec::default()
    })
}

fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// What identifies an event across daemon runs: keyword, letters, frame span and number
/// (capture and publish times differ).
type Identity = (u32, Vec<u32>, u64, u64, Option<u64>);

fn identity(events: &[EventRecord], stream: u32) -> Vec<Identity> {
    events
        .iter()
        .filter(|e| e.stream == stream)
        .map(|e| {
            (
                e.keyword,
                e.letters.clone(),
                e.start_frame,
                e.end_frame,
                e.event,
            )
        })
        .collect()
}

/// One daemon life that leaves stream 1's checkpoint in `state`: a 1500-frame replay (past the
/// 1200-frame fit, so a projection and a model are saved), then SIGTERM.
fn checkpoint_of_stream_1(env: &Env, state: &std::path::Path) -> serde_json::Value {
    let short = csv_part(env, &recording(1500), "short.csv", 0..1500);
    let mut daemon = Proc::daemon(env);
    assert_eq!(replay_stream(env, &short, 1), 1500);
    daemon.terminate();
    read_json(&state.join("stream-1.json"))
}

/// Checkpoints corrupted three ways, among them the projection of the wrong length that made a
/// worker panic (index out of range) and stall its stream silently, and the `next_event` that
/// made event numbers wrap: each is rejected when its stream's first frame arrives, at once with
/// an ERROR naming what is wrong, quarantined as `*.rejected`, and its stream starts afresh,
/// while another stream works throughout; every frame of every stream is processed.
#[test]
fn corrupted_checkpoints_are_rejected_at_once_and_their_streams_start_afresh() {
    let state = tempfile::tempdir().unwrap();
    let extra = format!("state_dir = \"{}\"\n{RING}", state.path().display());
    let env = Env::new("fault-checkpoints", &extra, "");
    let sound = checkpoint_of_stream_1(&env, state.path());
    let corrupt = |stream: u32, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut cp = sound.clone();
        cp["stream"] = stream.into();
        edit(&mut cp);
        let path = state.path().join(format!("stream-{stream}.json"));
        std::fs::write(&path, cp.to_string()).unwrap();
        cp.to_string()
    };
    let written = [
        corrupt(1, &|cp| {
            cp["stage"]["resume"]["projection"]["mean"]
                .as_array_mut()
                .unwrap()
                .pop();
        }),
        corrupt(2, &|cp| cp["next_event"] = u64::MAX.into()),
        corrupt(3, &|cp| {
            cp["stage"]["resume"]["projection"]["scale"][0] = 0.0.into()
        }),
    ];

    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let full = write_csv(&env, "full.csv", &recording(4800));
    let short = env.path("short.csv");
    assert_eq!(replay_stream(&env, &short, 1), 1500);
    assert_eq!(replay_stream(&env, &full, 0), 4800);
    assert_eq!(replay_stream(&env, &short, 2), 1500);
    assert_eq!(replay_stream(&env, &short, 3), 1500);
    // Logged while the daemon runs, not at its shutdown.
    let mut errors = Vec::new();
    for _ in 0..3 {
        errors.push(daemon.wait_stderr("rejected ("));
    }
    daemon.terminate();
    let events = listener.listened_events();
    errors.sort_by_key(|l| l.find("stream-").map(|i| l[i..].to_string()));
    let expect = [
        "stream-1.json rejected (projection unusable: mean has",
        "stream-2.json rejected (next_event = 18446744073709551615",
        "stream-3.json rejected (projection unusable: scale[0] = 0",
    ];
    for (line, what) in errors.iter().zip(expect) {
        assert!(line.contains("ERROR") && line.contains(what), "{line}");
        assert!(line.contains("starting the stream afresh"), "{line}");
    }
    for (stream, text) in (1..=3).zip(&written) {
        let rejected = state.path().join(format!("stream-{stream}.json.rejected"));
        assert_eq!(&std::fs::read_to_string(rejected).unwrap(), text);
        // Its new life wrote a sound checkpoint, numbered from 0.
        let cp = read_json(&state.path().join(format!("stream-{stream}.json")));
        let own = events.iter().filter(|e| e.stream == stream).count();
        assert_eq!(cp["next_event"], own as u64, "stream {stream}");
    }
    let stats = env.final_stats();
    assert_eq!((stats.checkpoints_rejected, stats.streams_failed), (3, 0));
    for s in &stats.streams {
        assert_eq!((s.processed, s.failed), (received_once(s), false), "{s:?}");
    }
    assert_eq!(daemon.stderr_count("model started"), 4, "each one afresh");
    assert!(identity(&events, 0).len() > 10, "stream 0 reported");
}

/// A stream whose stage panics (the fault-injection point, inside the guard a real panic
/// meets) fails alone, with one worker for all streams: an ERROR at once, its checkpoint
/// quarantined and not rewritten, its further frames rejected and counted, a counter in the
/// stats, and exit code 3; the other stream, on the same worker after the panic, publishes
/// exactly the events it publishes in a daemon of its own.
#[test]
fn a_panicking_stream_fails_alone_and_the_daemon_exits_3() {
    let state = tempfile::tempdir().unwrap();
    let extra = format!(
        "workers = 1\nstate_dir = \"{}\"\n{RING}",
        state.path().display()
    );
    let env = Env::new("fault-panic", &extra, "");
    let sound = checkpoint_of_stream_1(&env, state.path());
    let full = write_csv(&env, "full.csv", &recording(4800));
    let short = env.path("short.csv");

    // Stream 1 continues from its checkpoint (frames 0-1499) and panics 100 frames on.
    let mut daemon = Proc::daemon_env(&env, &[("ARTICULATE_FAILPOINT_PANIC", "1:1600")]);
    let mut listener = Proc::listen(&env);
    let (sent, mut undelivered) = replay_failed_stream(&env, &short, 1, 1500);
    assert_eq!(sent, 1500);
    let error = daemon.wait_stderr("stream failed");
    assert!(
        error.contains("ERROR") && error.contains("on frame 1600"),
        "{error}"
    );
    // The failed stream's publisher goes on: its frames are rejected from now on, and replay
    // is told.
    let (sent, later) = replay_failed_stream(&env, &short, 1, 3000);
    assert_eq!(sent, 1500);
    undelivered += later;
    assert_eq!(replay_stream(&env, &full, 0), 4800);
    daemon.signal(libc::SIGTERM);
    let status = daemon.wait_exit();
    assert_eq!(status.code(), Some(3), "{}", daemon.stderr_seen.join("\n"));
    assert_eq!(daemon.stderr_count("streams failed during its life"), 1);
    assert_eq!(daemon.stderr_count("daemon stopped cleanly"), 0);
    let events = listener.listened_events();

    let stats = env.final_stats();
    assert_eq!(stats.streams_failed, 1);
    let by_id: BTreeMap<u32, _> = stats.streams.iter().map(|s| (s.stream, s)).collect();
    let s1 = by_id[&1];
    assert!(s1.failed);
    // Every frame sent and taken arrived (a frame the replay sent again to a silent daemon is
    // rejected too, so received may exceed that).
    assert!(
        s1.received + undelivered >= 3000 && s1.processed == 100,
        "{undelivered} undelivered, {s1:?}"
    );
    assert_eq!(s1.accepted + s1.rejected["stream_failed"], s1.received);
    assert!(
        s1.rejected["stream_failed"] + later >= 1500,
        "{later} undelivered, {s1:?}"
    );
    assert_eq!(s1.processed + s1.discarded + s1.dropped, s1.accepted);
    assert_eq!(
        daemon.stderr_count("reason=\"stream_failed\""),
        1,
        "one WARN"
    );
    // Stream 0 got every frame once: accepted and processed, none lost. (Received may exceed
    // 4800 on a loaded machine: a frame lost in flight leaves a gap, the frames after it are
    // refused and sent again.)
    let s0 = by_id[&0];
    assert_eq!(
        (s0.accepted, s0.processed, s0.lost, s0.failed),
        (4800, 4800, 0, false),
        "{s0:?}"
    );
    // Quarantined, and not rewritten at shutdown: the next daemon does not repeat the failure.
    assert!(!state.path().join("stream-1.json").exists());
    let rejected = read_json(&state.path().join("stream-1.json.rejected"));
    assert_eq!(rejected, sound);
    assert!(state.path().join("stream-0.json").exists());

    // Stream 0 alone, in a daemon of its own with the same config and no checkpoints.
    let alone_state = tempfile::tempdir().unwrap();
    let extra = format!(
        "workers = 1\nstate_dir = \"{}\"\n{RING}",
        alone_state.path().display()
    );
    let alone = Env::new("fault-panic-alone", &extra, "");
    let mut daemon = Proc::daemon(&alone);
    let mut listener = Proc::listen(&alone);
    assert_eq!(replay_stream(&alone, &full, 0), 4800);
    daemon.terminate();
    let reference = identity(&listener.listened_events(), 0);
    assert!(reference.len() > 10, "{} events", reference.len());
    assert_eq!(identity(&events, 0), reference);
}

/// A second daemon on the same service names refuses to start with one `error:` line naming
/// the running one, and exits 2, leaving the first serving; a SIGKILLed daemon's lock is not
/// stale: the next daemon starts.
#[test]
fn a_second_daemon_on_the_same_services_refuses_to_start() {
    let env = Env::new("fault-second-daemon", "", "");
    let mut first = Proc::daemon(&env);
    let config = env.config.to_str().unwrap();
    let mut second = Proc::spawn(&["daemon", "--config", config], false);
    let status = second.wait_exit();
    assert_eq!(status.code(), Some(2), "{}", second.stderr_seen.join("\n"));
    let lines = &second.stderr_seen;
    assert_eq!(lines.len(), 1, "{lines:?}");
    let pid = first.child.id();
    assert!(
        lines[0].starts_with("error: another daemon is serving")
            && lines[0].contains(&env.frames)
            && lines[0].contains(&format!("pid {pid}, ")),
        "{}",
        lines[0]
    );
    // The first still serves: a replay reaches it.
    let csv = write_csv(&env, "rec.csv", &recording(300));
    assert_eq!(replay_stream(&env, &csv, 0), 300);
    first.signal(libc::SIGKILL);
    assert!(!first.wait_exit().success());
    let mut third = Proc::daemon(&env);
    third.terminate();
    assert_eq!(env.final_stats().streams.len(), 0);
}

/// A stream idle for `stream_idle_s` is released: finished (its last events published),
/// checkpointed and removed, so with `max_streams = 1` another stream id is served after it
/// (before, it was refused); the first id coming back continues from its checkpoint, its event
/// numbers and keyword ids going on.
#[test]
fn an_idle_stream_is_released_and_restored_when_it_comes_back() {
    let state = tempfile::tempdir().unwrap();
    let extra = format!(
        "max_streams = 1\nstream_idle_s = 3\nstate_dir = \"{}\"\n{RING}",
        state.path().display()
    );
    let env = Env::new("fault-idle", &extra, "");
    let synth = Synthetic::generate(&SynthSpec {
        seed: 3,
        n_frames: 9600,
        ..SynthSpec::default()
    });
    let first = csv_part(&env, &synth, "first.csv", 0..4800);
    let second = csv_part(&env, &synth, "second.csv", 4800..9600);
    let other = csv_part(&env, &synth, "other.csv", 0..600);

    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    assert_eq!(replay_stream(&env, &first, 0), 4800);
    let released = daemon.wait_stderr("idle stream released");
    assert!(released.contains("stream=0"), "{released}");
    let cp = read_json(&state.path().join("stream-0.json"));
    // Another id is served in the freed slot, and released in turn.
    assert_eq!(replay_stream(&env, &other, 5), 600);
    let released = daemon.wait_stderr("idle stream released");
    assert!(released.contains("stream=5"), "{released}");
    assert_eq!(replay_stream_from(&env, &second, 0, 4800), 4800);
    daemon.wait_stderr("stream continues from its checkpoint");
    // Its second life ends idle too: released once all of its frames were processed, so the
    // test waits for that line rather than racing the idle timer to the shutdown.
    let released = daemon.wait_stderr("idle stream released");
    assert!(released.contains("stream=0"), "{released}");
    assert!(released.contains("processed=4800"), "{released}");
    daemon.terminate();
    let events = listener.listened_events();

    let stats = env.final_stats();
    assert_eq!(stats.orphan_rejected["too_many_streams"], 0);
    assert_eq!(stats.streams_released, 3, "{stats:?}");
    let zero: Vec<&EventRecord> = events.iter().filter(|e| e.stream == 0).collect();
    let before = zero
        .iter()
        .filter(|e| e.event < cp["next_event"].as_u64())
        .count();
    assert!(
        before > 10 && zero.len() > before + 10,
        "{before} of {}",
        zero.len()
    );
    // One numbering over both lives of the stream, without a gap or a repeat.
    for (i, e) in zero.iter().enumerate() {
        assert_eq!(e.event, Some(i as u64));
    }
    let mut ids: BTreeMap<Vec<u32>, u32> = BTreeMap::new();
    for e in &zero {
        assert_eq!(
            *ids.entry(e.letters.clone()).or_insert(e.keyword),
            e.keyword
        );
    }
    // Every stream was released before the shutdown.
    assert!(stats.streams.is_empty(), "{stats:?}");
}

/// Capture times that run backwards (here the capture clock is set back 1000 s mid-stream) are
/// counted, given the stream's previous capture time, and warned of with their count; no event
/// ends before it starts.
#[test]
fn capture_times_running_backwards_are_counted_and_warned_of() {
    let env = Env::new("fault-backwards", RING, "");
    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let synth = recording(2400);
    let rec = &synth.recording;
    let node = ports::node(&format!("it-backwards-{}", std::process::id())).unwrap();
    let publisher = FramePublisher::new(&node, &env.frames).unwrap();
    let period_ns = 16_666_667u64;
    let base = 2_000_000_000_000u64;
    let mut values = vec![0f32; rec.n_dims];
    for t in 0..rec.n_frames() {
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        let clock = if t < 1300 {
            base
        } else {
            base - 1_000_000_000_000
        };
        let frame = Frame::new(0, t as u64, clock + t as u64 * period_ns, &values).unwrap();
        let timeout = std::time::Duration::from_secs(60);
        assert!(publisher.send_delivered(&node, &frame, timeout).unwrap());
    }
    daemon.terminate();
    let events = listener.listened_events();
    let s = &env.final_stats().streams[0];
    assert_eq!((s.accepted, s.processed), (2400, 2400));
    assert_eq!(s.capture_backwards, 1100);
    let warned = daemon.stderr_count("capture times ran backwards");
    assert_eq!(warned, 1, "{}", daemon.stderr_seen.join("\n"));
    assert!(events.iter().any(|e| e.end_frame > 1300), "{events:?}");
    for e in &events {
        assert!(e.end_ns >= e.start_ns, "{e:?}");
    }
}
