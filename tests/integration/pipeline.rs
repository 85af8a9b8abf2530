use articulate::metrics::{Span, unit_motion_scores};
use articulate::synth::{SynthSpec, Synthetic};
use std::collections::BTreeMap;

use crate::common::{Env, Proc, sent_frames};

/// The demo's configuration: the defaults with a ring that holds the whole recording.
const DEMO_CONFIG: &str = include_str!("../../examples/data/demo.toml");

/// Issue 4's acceptance test: daemon, replay at 10x real time and `listen --json` as three
/// processes on a seeded synthetic recording with planted unit motions. Alongside, a second
/// listener is SIGKILLed after its first event and a third is SIGSTOPped for the whole run (a
/// subscriber that never reads): the daemon must be unaffected by both.
#[test]
fn three_processes_find_the_planted_unit_motions_while_other_subscribers_die_or_stall() {
    // The demo's config holds the recording in the ring: the model may lag at 10x in a debug
    // build, and a dropped frame would make the result depend on timing.
    let env = Env::new("pipeline", "", DEMO_CONFIG);
    let synth = Synthetic::generate(&SynthSpec::default());
    let csv = env.path("rec.csv");
    synth
        .write_csv(&mut std::io::BufWriter::new(
            std::fs::File::create(&csv).unwrap(),
        ))
        .unwrap();
    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let mut doomed = Proc::listen(&env);
    let stalled = Proc::listen(&env);
    stalled.signal(libc::SIGSTOP);
    let mut replay = Proc::replay(&env, &csv, &["--speed", "10"]);
    // The doomed listener dies once events flow.
    let first = doomed
        .stdout
        .as_ref()
        .unwrap()
        .recv_timeout(crate::common::WATCHDOG);
    assert!(first.is_ok(), "no event reached the second listener");
    doomed.signal(libc::SIGKILL);
    assert!(!doomed.wait_exit().success());
    assert!(replay.wait_exit().success());
    let sent = sent_frames(&replay.stdout_lines());
    daemon.terminate();
    let events = listener.listened_events();
    stalled.signal(libc::SIGCONT);
    stalled.signal(libc::SIGTERM);

    // Every frame sent was received, accepted and processed.
    let stats = env.final_stats();
    let s = &stats.streams[0];
    assert_eq!(sent, synth.recording.n_frames() as u64);
    assert_eq!(
        (s.received, s.accepted, s.processed, s.dropped),
        (sent, sent, sent, 0)
    );
    // Every event the daemon published reached the healthy listener, in order.
    assert_eq!(events.len() as u64, stats.events_published);
    assert_eq!(events.len() as u64, s.events);
    assert!(events.iter().enumerate().all(|(i, e)| e.event == i as u64));
    // Keyword ids are stable for the same letters.
    let mut ids: BTreeMap<Vec<u32>, u32> = BTreeMap::new();
    for e in &events {
        assert_eq!(
            *ids.entry(e.letters.clone()).or_insert(e.keyword),
            e.keyword
        );
        assert!(e.end_frame > e.start_frame && e.end_ns > e.start_ns);
    }
    // The events' spans match the planted occurrences one to one (seed study: r_c >= 0.5).
    let detected: Vec<Span> = events
        .iter()
        .map(|o| Span {
            start: o.start_frame,
            end: o.end_frame,
        })
        .collect();
    let score = unit_motion_scores(&synth.planted_spans(), &detected, 0.5);
    eprintln!("{score:?}, {} keywords", ids.len());
    assert!(score.precision >= 0.8 && score.recall >= 0.8, "{score:?}");
}
