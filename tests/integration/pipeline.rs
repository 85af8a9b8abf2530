use articulate::metrics::{Span, unit_motion_scores};
use articulate::synth::{SynthSpec, Synthetic};
use std::collections::BTreeMap;

use crate::common::{Env, Proc, received_once, sent_frames, write_csv};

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
    let csv = write_csv(&env, "rec.csv", &synth);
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
        (received_once(s), s.accepted, s.processed, s.dropped),
        (sent, sent, sent, 0),
        "{s:?}"
    );
    // Every event the daemon published reached the healthy listener, in order.
    assert_eq!(events.len() as u64, stats.events_published);
    assert_eq!(events.len() as u64, s.events);
    assert!(
        events
            .iter()
            .enumerate()
            .all(|(i, e)| e.event == Some(i as u64))
    );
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
    let detected: Vec<Span> = events.iter().map(|e| e.span()).collect();
    let score = unit_motion_scores(&synth.planted_spans(), &detected, 0.5);
    eprintln!("{score:?}, {} keywords", ids.len());
    assert!(score.precision >= 0.8 && score.recall >= 0.8, "{score:?}");
}

/// The events of stream `id` when its recording is fed to the per-stream pipeline alone, in
/// this process, as a daemon worker does (same config, same f32 values, the same refits).
fn alone(
    config: &articulate::config::Config,
    id: u32,
    csv: &std::path::Path,
) -> Vec<(u32, Vec<u32>, u64, u64)> {
    let rec = articulate::frame::Recording::read(csv).unwrap();
    let config = std::sync::Arc::new(config.clone());
    let run =
        articulate::offline::live_model::LiveModel::run_as_daemon(config, id, &rec, None).unwrap();
    run.occurrences
        .into_iter()
        .map(|o| {
            (
                o.word.keyword,
                o.word.letters,
                o.word.start_frame,
                o.word.end_frame,
            )
        })
        .collect()
}

/// Several capture processes at once: three replays (streams 0, 1, 2, each its own seeded
/// recording) into one daemon whose two workers share the streams. Every frame of every stream
/// is received and processed, each stream numbers its events from 0, and each stream's events
/// are exactly those of its recording run alone through the same pipeline (no state leaks
/// between streams sharing workers), matching its planted units.
#[test]
fn three_streams_share_the_worker_pool_and_each_finds_its_own_units() {
    let extra = format!("{DEMO_CONFIG}\nworkers = 2\n");
    let env = Env::new("streams", "", &extra);
    let config = articulate::config::Config::load(&env.config).unwrap();
    let recordings: Vec<(Synthetic, std::path::PathBuf)> = (0..3u64)
        .map(|k| {
            let synth = Synthetic::generate(&SynthSpec {
                seed: 20 + k,
                ..SynthSpec::default()
            });
            let csv = write_csv(&env, &format!("rec{k}.csv"), &synth);
            (synth, csv)
        })
        .collect();
    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let mut replays: Vec<Proc> = recordings
        .iter()
        .enumerate()
        .map(|(k, (_, csv))| Proc::replay(&env, csv, &["--speed", "0", "--stream", &k.to_string()]))
        .collect();
    let sent: Vec<u64> = replays
        .iter_mut()
        .map(|r| {
            assert!(r.wait_exit().success());
            sent_frames(&r.stdout_lines())
        })
        .collect();
    daemon.terminate();
    let events = listener.listened_events();
    let stats = env.final_stats();
    assert_eq!(stats.streams.len(), 3);
    assert_eq!(events.len() as u64, stats.events_published);
    let mut recall = 0.0;
    for (k, (synth, csv)) in recordings.iter().enumerate() {
        let s = stats.streams.iter().find(|s| s.stream == k as u32).unwrap();
        let n = synth.recording.n_frames() as u64;
        assert_eq!(sent[k], n);
        assert_eq!(
            (received_once(s), s.accepted, s.processed, s.dropped),
            (n, n, n, 0),
            "{s:?}"
        );
        let mut mine: Vec<_> = events.iter().filter(|e| e.stream == k as u32).collect();
        assert_eq!(mine.len() as u64, s.events);
        assert!(
            mine.iter()
                .enumerate()
                .all(|(i, e)| e.event == Some(i as u64))
        );
        // The occurrences (the bout events come from them: the same or not at all).
        mine.retain(|e| e.kind == articulate::chunk::EventKind::Occurrence);
        let got: Vec<(u32, Vec<u32>, u64, u64)> = mine
            .iter()
            .map(|e| (e.keyword, e.letters.clone(), e.start_frame, e.end_frame))
            .collect();
        assert_eq!(got, alone(&config, k as u32, csv), "stream {k}");
        let detected: Vec<Span> = mine.iter().map(|e| e.span()).collect();
        let score = unit_motion_scores(&synth.planted_spans(), &detected, 0.5);
        eprintln!("stream {k}: P {:.2} R {:.2}", score.precision, score.recall);
        assert!(score.precision >= 0.8, "stream {k}: {score:?}");
        recall += score.recall / 3.0;
    }
    assert!(recall >= 0.8, "mean recall {recall:.2}");
}

/// Units that return after a phase away longer than the window (and after a 10-minute rest in
/// stream time) through daemon, `replay --speed 0` and `listen` as real processes: the rolling
/// posterior remembers their states, so each returning unit is reported under the keyword id it
/// had before, in at least 95% of its occurrences, with at most 1.5 keyword ids per unit; and
/// the daemon's events are exactly those of the same recording through the pipeline in process.
#[test]
fn returning_units_keep_their_keyword_ids_after_a_long_absence() {
    for (pause_s, name) in [(0.0, "returning"), (600.0, "paused")] {
        // A ring that holds the whole recording (46 800 frames with the pause).
        let env = Env::new(name, "", "[daemon]\nring_frames = 65536\n");
        let config = articulate::config::Config::load(&env.config).unwrap();
        let synth = Synthetic::generate(&SynthSpec::returning(0, pause_s));
        let csv = write_csv(&env, "rec.csv", &synth);
        let mut daemon = Proc::daemon(&env);
        let mut listener = Proc::listen(&env);
        let mut replay = Proc::replay(&env, &csv, &["--speed", "0"]);
        assert!(replay.wait_exit().success());
        assert_eq!(
            sent_frames(&replay.stdout_lines()),
            synth.recording.n_frames() as u64
        );
        daemon.terminate();
        let events = listener.listened_occurrences();
        let got: Vec<(u32, Vec<u32>, u64, u64)> = events
            .iter()
            .map(|e| (e.keyword, e.letters.clone(), e.start_frame, e.end_frame))
            .collect();
        assert_eq!(got, alone(&config, 0, &csv), "{name}");
        let spans: Vec<(Span, u32)> = events.iter().map(|e| (e.span(), e.keyword)).collect();
        let id = synth.phase_identity(&spans, 0.5);
        eprintln!("{name}: {id:?}");
        assert!(id.returning >= 20, "{name}: {id:?}");
        assert!(id.returning_with_first_id >= 0.95, "{name}: {id:?}");
        // Without memory: 3-5 ids per unit; with it 1.00 here, 1.60 on average over seeds 0-9
        // in process (1.55 over 0-59: the first minute's lexicon variants).
        assert!(id.keywords_per_unit <= 1.5, "{name}: {id:?}");
        let (first, last) = (id.recall[0], id.recall[id.recall.len() - 1]);
        assert!(first >= 0.8 && last >= 0.8, "{name}: {id:?}");
    }
}

/// A live model from a batch fit through real processes: `segment --save-model` on the first
/// half of a recording, `keywords --json` lists its keywords, and `daemon --model` starts the
/// stream of the second half (replayed with its own sequence numbers) from it: the first event is
/// decided within 10 s of the stream's start (no fit wait), nearly every event carries a batch
/// keyword id, and the events find the second half's planted units.
#[test]
fn a_daemon_started_from_a_batch_model_reports_batch_keywords_from_the_start() {
    let synth = Synthetic::generate(&SynthSpec {
        seed: 5,
        n_frames: 9600,
        ..SynthSpec::default()
    });
    let dir = tempfile::tempdir().unwrap();
    let mut csv = Vec::new();
    synth.write_csv(&mut csv).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let write = |name: &str, rows: &[&str]| {
        let path = dir.path().join(name);
        std::fs::write(&path, format!("{}\n{}\n", lines[0], rows.join("\n"))).unwrap();
        path
    };
    let (first, second) = (
        write("h1.csv", &lines[1..4801]),
        write("h2.csv", &lines[4801..]),
    );
    let model = dir.path().join("m.json");
    let mut fit = Proc::spawn(
        &[
            "segment",
            first.to_str().unwrap(),
            "--save-model",
            model.to_str().unwrap(),
        ],
        false,
    );
    assert!(fit.wait_exit().success());
    let mut list = Proc::spawn(&["keywords", model.to_str().unwrap(), "--json"], true);
    assert!(list.wait_exit().success());
    let batch: std::collections::BTreeSet<u32> = list
        .stdout_lines()
        .iter()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["id"]
                .as_u64()
                .unwrap() as u32
        })
        .collect();
    assert!(batch.len() >= 2, "{batch:?}");
    let extra = format!(
        "[daemon]\nmodel = \"{}\"\nring_frames = 16384\n",
        model.display()
    );
    let env = Env::new("model", "", &extra);
    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let mut replay = Proc::replay(&env, &second, &["--speed", "0", "--first-sequence", "4800"]);
    assert!(replay.wait_exit().success());
    daemon.terminate();
    let events = listener.listened_events();
    assert!(!events.is_empty());
    let first_decided = events.iter().filter_map(|e| e.decided_frame).min().unwrap();
    assert!(
        first_decided < 4800 + 600,
        "first event decided at frame {first_decided}"
    );
    let known = events.iter().filter(|e| batch.contains(&e.keyword)).count();
    assert!(
        known as f64 >= 0.9 * events.len() as f64,
        "{known} of {}",
        events.len()
    );
    let planted: Vec<Span> = synth
        .planted_spans()
        .into_iter()
        .filter(|p| p.start >= 4800)
        .collect();
    let detected: Vec<Span> = events.iter().map(|e| e.span()).collect();
    let score = unit_motion_scores(&planted, &detected, 0.5);
    eprintln!("{score:?}; first event decided at {first_decided}; {known} batch ids");
    assert!(score.precision >= 0.8 && score.recall >= 0.8, "{score:?}");
}

/// A model file that is missing or not a model: `keywords` and `daemon --model` say so in one
/// `error:` line and exit 2.
#[test]
fn a_bad_model_file_is_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.json");
    std::fs::write(&junk, "{\"schema\": 1}").unwrap();
    let missing = dir.path().join("missing.json");
    let env = Env::new("badmodel", "", "");
    for args in [
        vec!["keywords", missing.to_str().unwrap()],
        vec!["keywords", junk.to_str().unwrap()],
        vec![
            "daemon",
            "--config",
            env.config.to_str().unwrap(),
            "--model",
            junk.to_str().unwrap(),
        ],
    ] {
        let out = std::process::Command::new(crate::common::bin())
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(errors.len(), 1, "{args:?}: {stderr}");
        assert!(
            errors[0].contains("missing.json") || errors[0].contains("not a model file"),
            "{args:?}: {stderr}"
        );
    }
}

/// The README's first command, `articulate demo` (here at `--speed 0`): a daemon and a replay of
/// the bundled recording as child processes, events printed, and its summary scoring them
/// against the planted unit motions (measured: precision 1.00, recall 1.00).
#[test]
fn the_demo_finds_the_unit_motions_of_the_bundled_recording() {
    let out = super::common::articulate(&["demo", "--speed", "0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8(out.stdout).unwrap();
    let summary = stdout
        .lines()
        .find(|l| l.starts_with("against the"))
        .unwrap_or_else(|| panic!("no summary in {stdout}"));
    let figure = |name: &str| -> f64 {
        let rest =
            &summary[summary.find(name).unwrap_or_else(|| panic!("{summary}")) + name.len()..];
        rest.trim_start()
            .split(|c: char| c == ',' || c.is_whitespace())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(figure("precision") >= 0.9, "{summary}");
    assert!(figure("recall") >= 0.9, "{summary}");
}

/// Repetition bouts through real processes: ten recordings whose planted units are each
/// performed 3-10 times back to back, replayed at once into one daemon (recording k on stream
/// k) and listened to. Each stream's bout events (kind, keyword, frames, count) are exactly
/// those of the same recording through the daemon's pipeline in process, and nearly every
/// planted bout gets a `bout_started` within its first two repetitions and a `bout_ended`
/// with its exact count (measured: of 226 bouts, 211 started in time and 205 counted exactly;
/// per stream 1-10, started / exact of bouts: 23/22 of 23, 13/18 of 20, 23/24 of 26, 23/22 of
/// 23, 23/22 of 25, 20/18 of 21, 24/21 of 24, 22/20 of 22, 20/19 of 22, 20/19 of 20).
#[test]
fn bouts_of_repeated_units_are_reported_live_with_their_counts() {
    let env = Env::new("bouts", "", "[daemon]\nring_frames = 65536\n");
    let config = std::sync::Arc::new(articulate::config::Config::load(&env.config).unwrap());
    let recordings: Vec<(u32, Synthetic, std::path::PathBuf)> = (1..=10)
        .map(|k: u32| {
            let synth = Synthetic::generate(&SynthSpec {
                seed: u64::from(k),
                n_frames: 14_400,
                repetitions: [3, 10],
                ..SynthSpec::default()
            });
            let csv = write_csv(&env, &format!("rec{k}.csv"), &synth);
            (k, synth, csv)
        })
        .collect();
    let mut daemon = Proc::daemon(&env);
    let mut listener = Proc::listen(&env);
    let mut replays: Vec<Proc> = recordings
        .iter()
        .map(|(k, _, csv)| Proc::replay(&env, csv, &["--speed", "0", "--stream", &k.to_string()]))
        .collect();
    for r in &mut replays {
        assert!(r.wait_exit().success(), "{}", r.stderr_seen.join("\n"));
    }
    daemon.terminate();
    let listened = listener.listened_events();
    let (mut n, mut started, mut exact) = (0, 0, 0);
    for (k, synth, csv) in &recordings {
        let got: Vec<_> = listened
            .iter()
            .filter(|e| e.stream == *k && e.kind != articulate::chunk::EventKind::Occurrence)
            .map(|e| {
                (
                    e.kind,
                    e.keyword,
                    e.start_frame,
                    e.end_frame,
                    e.count.unwrap(),
                )
            })
            .collect();
        let rec = articulate::frame::Recording::read(csv).unwrap();
        let run = articulate::offline::live_model::LiveModel::run_as_daemon(
            config.clone(),
            *k,
            &rec,
            None,
        )
        .unwrap();
        let want: Vec<_> = run
            .bouts
            .iter()
            .map(|o| {
                (
                    o.kind,
                    o.word.keyword,
                    o.word.start_frame,
                    o.word.end_frame,
                    o.count,
                )
            })
            .collect();
        assert_eq!(got, want, "stream {k}");
        let events: Vec<_> = got
            .iter()
            .map(|&(kind, _, a, e, c)| (kind, a, e, c))
            .collect();
        let (b, st, ex) = synth.bout_recovery(&events);
        eprintln!("stream {k}: {b} bouts, {st} started in time, {ex} with their exact count");
        (n, started, exact) = (n + b, started + st, exact + ex);
    }
    assert!(n >= 200, "{n} planted bouts");
    assert!(
        started as f64 >= 0.88 * n as f64,
        "{started} of {n} started in time"
    );
    assert!(
        exact as f64 >= 0.88 * n as f64,
        "{exact} of {n} with their count"
    );
}
