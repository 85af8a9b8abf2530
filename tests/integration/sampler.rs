//! The sampler on the reference peer's data, and the `segment` command as a user runs it.

use super::common::articulate;
use std::path::{Path, PathBuf};

use articulate::config::Config;
use articulate::formats::read_all;
use articulate::frame::Recording;
use articulate::metrics::hamming_error;
use articulate::offline::segment::segment;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn truth() -> Vec<i64> {
    std::fs::read_to_string(data("peer_T6000.labels"))
        .unwrap()
        .lines()
        .map(|l| l.trim().parse().unwrap())
        .collect()
}

fn hamming_of(config: &Config) -> (f64, usize) {
    let recs: Vec<Recording> = read_all(&[data("peer_T6000.csv")]).unwrap();
    let out = segment(&recs, config, |_, _| {}).unwrap();
    let pred: Vec<i64> = out.labels[0].iter().map(|&z| z as i64).collect();
    (hamming_error(&truth(), &pred), out.model.states_used.len())
}

/// Issue 2: on the peer's T = 6000 chain, Hamming error <= 0.01 after 100 sweeps with L = 20,
/// with the peer's hyperparameters (pyhsmm reached 0.0003-0.0005 on it).
#[test]
fn reference_chain_with_the_peer_settings() {
    let config = Config::load(&data("peer.toml")).unwrap();
    for seed in [0, 1] {
        let mut c = config.clone();
        c.sampler.seed = seed;
        let (h, used) = hamming_of(&c);
        assert!(h <= 0.01, "seed {seed}: Hamming {h} with {used} states");
    }
}

/// The study's own hyperparameters (alpha = gamma = 0.1, kappa = 1, auto priors) on the same chain.
#[test]
fn reference_chain_with_the_study_settings() {
    let mut config = Config::default();
    config.reduce.variance_kept = 1.0;
    config.model.truncation = 20;
    let (h, used) = hamming_of(&config);
    assert!(h <= 0.01, "Hamming {h} with {used} states");
}

#[test]
fn segment_writes_labels_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("small.csv");
    // 3 channels, two regimes of 100 frames each with a header row.
    let mut text = String::from("a,b,c\n");
    for t in 0..200 {
        let base = if t < 100 { 0.0 } else { 5.0 };
        let w = (t as f64 * 0.37).sin() * 0.3;
        text.push_str(&format!("{},{},{}\n", base + w, -base + 0.5 * w, 0.1 * w));
    }
    std::fs::write(&csv, text).unwrap();
    let labels = dir.path().join("labels");
    let out = dir.path().join("out.json");
    let o = articulate(&[
        "segment",
        csv.to_str().unwrap(),
        "--sweeps",
        "20",
        "--truncation",
        "5",
        "--labels-dir",
        labels.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lab = std::fs::read_to_string(labels.join("small.labels")).unwrap();
    let z: Vec<u32> = lab.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(z.len(), 200);
    assert_ne!(z[10], z[150], "the two regimes get different states");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    assert_eq!(json["trace"].as_array().unwrap().len(), 20);
    assert_eq!(json["reduction"]["dims_in"], 3);
    assert!(json["seconds_per_sweep"].as_f64().unwrap() > 0.0);
    assert_eq!(json["model"]["pi"].as_array().unwrap().len(), 5);
}

#[test]
fn segment_rejects_bad_input_with_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "1,2\n3,x\n").unwrap();
    let o = articulate(&["segment", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        err.trim(),
        format!("error: {}:2: column 2: not a number: \"x\"", bad.display())
    );
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[model]\nkapa = 1.0\n").unwrap();
    let good = dir.path().join("good.csv");
    std::fs::write(&good, "1,2\n3,4\n5,7\n").unwrap();
    let o = articulate(&[
        "segment",
        good.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("kapa") && err.lines().count() == 1, "{err}");
    let o = articulate(&["segment", dir.path().join("missing.csv").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.csv"));
}

/// Issue 3, item 6: `segment` chunks its labels; a planted unit motion (three elemental motions
/// in a fixed order, 10 times between random fillers) comes out as a keyword with its
/// occurrences, in the JSON and as events in `--events-out`.
#[test]
fn segment_finds_a_planted_unit_motion() {
    use rand::RngExt;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = articulate::rng::seeded(4);
    let means = [
        [0.0, 0.0, 0.0],
        [6.0, 0.0, 0.0],
        [0.0, 6.0, 0.0],
        [0.0, 0.0, 6.0],
        [6.0, 6.0, 0.0],
        [-6.0, 0.0, 6.0],
    ];
    let mut states: Vec<usize> = Vec::new();
    let mut planted = Vec::new();
    for _ in 0..10 {
        for _ in 0..rng.random_range(1..3) {
            states.push(3 + rng.random_range(0..3));
        }
        planted.push(states.len());
        states.extend([0, 1, 2]);
    }
    states.push(3);
    let mut text = String::new();
    let mut planted_frames = Vec::new();
    let mut frame = 0usize;
    for (i, &s) in states.iter().enumerate() {
        if planted.contains(&i) {
            planted_frames.push(frame);
        }
        for _ in 0..rng.random_range(25..35) {
            let row: Vec<String> = means[s]
                .iter()
                .map(|m| {
                    format!(
                        "{:.6}",
                        m + 0.5 * Distribution::<f64>::sample(&StandardNormal, &mut rng)
                    )
                })
                .collect();
            text.push_str(&row.join(","));
            text.push('\n');
            frame += 1;
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("planted.csv");
    std::fs::write(&csv, text).unwrap();
    let (out, events) = (dir.path().join("o.json"), dir.path().join("ev.jsonl"));
    let o = articulate(&[
        "segment",
        csv.to_str().unwrap(),
        "--truncation",
        "12",
        "--out",
        out.to_str().unwrap(),
        "--events-out",
        events.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    let keywords = json["chunking"]["keywords"].as_array().unwrap();
    let unit = keywords
        .iter()
        .find(|k| k["letters"].as_array().unwrap().len() == 3)
        .unwrap_or_else(|| panic!("no 3-letter keyword among {keywords:?}"));
    let starts: Vec<usize> = unit["occurrences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["start_frame"].as_u64().unwrap() as usize)
        .collect();
    let hits = planted_frames
        .iter()
        .filter(|&&p| starts.iter().any(|&s| s.abs_diff(p) <= 3))
        .count();
    assert!(
        hits >= 9,
        "planted at {planted_frames:?}, found at {starts:?}"
    );
    let lines = std::fs::read_to_string(events).unwrap();
    let n_occ: usize = keywords
        .iter()
        .map(|k| k["occurrences"].as_array().unwrap().len())
        .sum();
    assert_eq!(lines.lines().count(), n_occ);
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    for key in [
        "stream",
        "keyword",
        "letters",
        "start_frame",
        "end_frame",
        "start_ns",
        "end_ns",
    ] {
        assert!(first.get(key).is_some(), "event lacks {key}: {first}");
    }
}
