use std::collections::BTreeMap;

use articulate::frame::frame_index;
use articulate::metrics::{Span, unit_motion_scores};
use articulate::online::EventRecord;
use articulate::synth::{SynthSpec, Synthetic};

use crate::common::{Env, Proc, csv_part, sent_frames};

/// A ring that holds a whole recording (no drop may make the result depend on timing).
const RING: &str = "[daemon]\nring_frames = 16384\n";

/// One daemon life: start, replay `csv` as fast as it is taken, SIGTERM; the events listened.
fn life(
    env: &Env,
    csv: &std::path::Path,
    first_sequence: usize,
    frames: u64,
) -> (Vec<EventRecord>, Proc) {
    let mut daemon = Proc::daemon(env);
    let mut listener = Proc::listen(env);
    let first = first_sequence.to_string();
    let args = ["--speed", "0", "--first-sequence", &first];
    let mut replay = Proc::replay(env, csv, &args);
    assert!(replay.wait_exit().success());
    assert_eq!(sent_frames(&replay.stdout_lines()), frames);
    daemon.terminate();
    let events = listener.listened_events();
    (events, daemon)
}

/// `daemon.state_dir`: a daemon stopped with SIGTERM writes its streams' checkpoints; the next
/// daemon continues each stream from it exactly: its projection and running model (no new PCA
/// or start), the chunker's history and keyword registry, the refits still due, event numbers
/// continuing. The second life
/// replays the rest of the recording, its frames numbered on from the first's (a stream's
/// sequence numbers go on across daemon lives).
#[test]
fn a_restarted_daemon_continues_its_stream_from_the_checkpoint() {
    let state = tempfile::tempdir().unwrap();
    let extra = format!(
        "state_dir = \"{}\"\ncheckpoint_interval_s = 3600.0",
        state.path().display()
    );
    let env = Env::new("checkpoint", &extra, RING);
    let synth = Synthetic::generate(&SynthSpec {
        seed: 3,
        n_frames: 9600,
        ..SynthSpec::default()
    });
    let half = synth.recording.n_frames() / 2;
    let first = csv_part(&env, &synth, "first.csv", 0..half);
    let second = csv_part(&env, &synth, "second.csv", half..synth.recording.n_frames());

    let (events1, _) = life(&env, &first, 0, half as u64);
    assert!(
        events1.len() > 10,
        "{} events in the first life",
        events1.len()
    );
    let file = state.path().join("stream-0.json");
    let cp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(cp["stream"], 0);
    assert_eq!(cp["next_event"], events1.len() as u64);

    let rest = (synth.recording.n_frames() - half) as u64;
    let (events2, daemon2) = life(&env, &second, half, rest);
    assert_eq!(
        daemon2.stderr_count("stream continues from its checkpoint"),
        1
    );
    // The running model itself was saved and continues, and so do the young stream's refits
    // (the next is due at 120 s, within the second life).
    assert!(cp["stage"]["resume"]["model"].is_object());
    assert_eq!(daemon2.stderr_count("refitted on the stream's frames"), 1);
    assert_eq!(
        daemon2.stderr_count("projection ready"),
        2,
        "the saved projection is used, then the refit's own"
    );
    assert_eq!(daemon2.stderr_count("model started"), 0, "no new start");
    // Event numbers continue.
    assert!(!events2.is_empty());
    for (i, e) in events2.iter().enumerate() {
        assert_eq!(e.event, Some((events1.len() + i) as u64));
    }
    // The keyword registry survived: a letter sequence has one id over both lives, and the
    // restored model's states keep their letters, so the second life reports keywords of the
    // first under their ids.
    let mut ids: BTreeMap<Vec<u32>, u32> = BTreeMap::new();
    for e in events1.iter().chain(&events2) {
        assert_eq!(
            *ids.entry(e.letters.clone()).or_insert(e.keyword),
            e.keyword
        );
    }
    let known: std::collections::BTreeSet<u32> = events1.iter().map(|e| e.keyword).collect();
    let again = events2
        .iter()
        .filter(|e| known.contains(&e.keyword))
        .count();
    assert!(
        again * 2 > events2.len(),
        "{again} of {} events are keywords of the first life",
        events2.len()
    );
    // And the second life finds the planted units of the second half.
    let half_frame = frame_index(half);
    let planted: Vec<Span> = synth
        .planted
        .iter()
        .filter(|p| p.start_frame >= half_frame)
        .map(|p| Span {
            start: p.start_frame,
            end: p.end_frame,
        })
        .collect();
    let detected: Vec<Span> = events2.iter().map(|e| e.span()).collect();
    let score = unit_motion_scores(&planted, &detected, 0.5);
    eprintln!("second life: {score:?}");
    assert!(score.precision >= 0.8 && score.recall >= 0.8, "{score:?}");
}

/// A checkpoint that cannot be used (here: not JSON) is set aside as `*.rejected`, with an
/// ERROR naming it, and the stream starts afresh; the daemon keeps running and writes a new
/// checkpoint at shutdown.
#[test]
fn an_unusable_checkpoint_is_set_aside_and_the_stream_starts_afresh() {
    let state = tempfile::tempdir().unwrap();
    let extra = format!("state_dir = \"{}\"", state.path().display());
    let env = Env::new("checkpoint-bad", &extra, RING);
    let file = state.path().join("stream-0.json");
    std::fs::write(&file, "{ not json").unwrap();
    let synth = Synthetic::generate(&SynthSpec {
        n_frames: 2400,
        ..SynthSpec::default()
    });
    let csv = csv_part(&env, &synth, "rec.csv", 0..2400);
    let (_, daemon) = life(&env, &csv, 0, 2400);
    assert_eq!(
        daemon.stderr_count("starting the stream afresh"),
        1,
        "{}",
        daemon.stderr_seen.join("\n")
    );
    assert_eq!(daemon.stderr_count("model started"), 1);
    let rejected = state.path().join("stream-0.json.rejected");
    assert_eq!(std::fs::read_to_string(rejected).unwrap(), "{ not json");
    let cp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(cp["stream"], 0);
    let s = &env.final_stats().streams[0];
    assert_eq!((s.accepted, s.processed), (2400, 2400));
}
