//! The sampler on the reference peer's data, and the `segment` command as a user runs it.

use std::path::{Path, PathBuf};
use std::process::Command;

use articulate::config::Config;
use articulate::frame::{Recording, read_all};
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
fn issue_2_reference_chain_with_the_peer_settings() {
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
fn issue_2_reference_chain_with_the_study_settings() {
    let mut config = Config::default();
    config.reduce.variance_kept = 1.0;
    config.model.truncation = 20;
    let (h, used) = hamming_of(&config);
    assert!(h <= 0.01, "Hamming {h} with {used} states");
}

fn articulate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_articulate"))
        .args(args)
        .output()
        .unwrap()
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
