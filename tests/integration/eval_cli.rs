//! `articulate eval` and `segment --model/--report` as a user runs them: the real binary on small files.

use std::path::Path;
use std::process::{Command, Output};

fn articulate(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_articulate"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    super::common::write_file(dir, name, text)
        .display()
        .to_string()
}

fn stdout_json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn labels_pairs_and_directories_pooled_and_per_file() {
    let dir = tempfile::tempdir().unwrap();
    let (truth, pred) = (dir.path().join("truth"), dir.path().join("pred"));
    std::fs::create_dir_all(&truth).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    // a: confusion [[2, 1], [0, 2]] (Hamming 1/5); b: [[1, 0], [2, 1]] (Hamming 2/4); pooled
    // [[2, 2, 0], [0, 4, 1]]: 6 of 9 matched.
    write(&truth, "a.labels", "1\n1\n1\n2\n2\n");
    write(&pred, "a.labels", "7\n7\n8\n8\n8\n");
    write(&truth, "b.labels", "1\n2\n2\n2\n");
    write(&pred, "b.labels", "8\n8\n8\n9\n");
    let t = truth.display().to_string();
    let p = pred.display().to_string();
    let json = stdout_json(&articulate(&[
        "eval",
        "--truth-dir",
        &t,
        "--pred-dir",
        &p,
        "--json",
    ]));
    assert!((json["hamming"].as_f64().unwrap() - 3.0 / 9.0).abs() < 1e-12);
    assert!((json["many_to_one"].as_f64().unwrap() - 2.0 / 9.0).abs() < 1e-12);
    assert_eq!(
        (json["true_labels"].as_u64(), json["pred_labels"].as_u64()),
        (Some(2), Some(3))
    );
    assert_eq!(json["per_file"][0]["name"], "a");
    assert!((json["per_file"][0]["hamming"].as_f64().unwrap() - 0.2).abs() < 1e-12);
    assert!((json["per_file"][1]["hamming"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    // The same pairs given one by one.
    let ta = truth.join("a.labels").display().to_string();
    let pa = pred.join("a.labels").display().to_string();
    let out = articulate(&["eval", "--truth", &ta, "--pred", &pa]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.lines().next().unwrap().contains("hamming"), "{text}");
    assert!(text.contains("pooled") && text.contains("0.2000"), "{text}");
    // Mismatched lengths are an error naming both files, exit 2.
    let out = articulate(&[
        "eval",
        "--truth",
        &ta,
        "--pred",
        &truth.join("b.labels").display().to_string(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("has 5 labels but") && err.contains("b.labels has 4"),
        "{err}"
    );
    let out = articulate(&["eval", "--truth", &ta]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn unit_motion_events_by_concordance_rate() {
    let dir = tempfile::tempdir().unwrap();
    let s = write(
        dir.path(),
        "s.json",
        r#"{"segments":[{"start":0,"end":10},{"start":10,"end":20},{"start":30,"end":40}]}"#,
    );
    let e = write(
        dir.path(),
        "ev.jsonl",
        "{\"stream\":0,\"keyword\":1,\"letters\":[3,4],\"start_frame\":0,\"end_frame\":9,\"start_ns\":0,\"end_ns\":9}\n\
         {\"stream\":0,\"keyword\":2,\"letters\":[5],\"start_frame\":12,\"end_frame\":20,\"start_ns\":0,\"end_ns\":1}\n\
         {\"stream\":0,\"keyword\":1,\"letters\":[3,4],\"start_frame\":50,\"end_frame\":60,\"start_ns\":0,\"end_ns\":1}\n",
    );
    let json = stdout_json(&articulate(&[
        "eval",
        "--truth-segments",
        &s,
        "--events",
        &e,
        "--json",
    ]));
    // r_c 18/19 and 16/18 = 8/9: two matches of three events and three segments.
    assert_eq!(json["matched"], 2);
    assert!((json["precision"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
    assert!((json["recall"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
    let mean = (18.0 / 19.0 + 8.0 / 9.0) / 2.0;
    assert!((json["mean_rc"].as_f64().unwrap() - mean).abs() < 1e-12);
    // A threshold above 8/9 keeps one match.
    let json = stdout_json(&articulate(&[
        "eval",
        "--truth-segments",
        &s,
        "--events",
        &e,
        "--min-rc",
        "0.9",
        "--json",
    ]));
    assert_eq!(json["matched"], 1);
    let out = articulate(&[
        "eval",
        "--truth-segments",
        &s,
        "--events",
        &e,
        "--min-rc",
        "2",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

/// One event line as `segment --events-out` writes it.
fn event(keyword: u32, start: u64, end: u64) -> String {
    format!(
        "{{\"stream\":0,\"keyword\":{keyword},\"letters\":[3],\"start_frame\":{start},\"end_frame\":{end},\"start_ns\":0,\"end_ns\":0}}\n"
    )
}

/// Labels from (label, frames) runs, one per line.
fn labels_of(runs: &[(i64, usize)]) -> String {
    runs.iter()
        .flat_map(|&(label, n)| std::iter::repeat_n(format!("{label}\n"), n))
        .collect()
}

#[test]
fn unit_motion_events_against_labels_by_identity() {
    let dir = tempfile::tempdir().unwrap();
    // Background 0 between runs: A [2,8) class 5, B [10,16) class 6, C [18,24) class 5,
    // D [26,32) class 6, E [34,40) class 7.
    let l = write(
        dir.path(),
        "l.labels",
        &labels_of(&[
            (0, 2),
            (5, 6),
            (0, 2),
            (6, 6),
            (0, 2),
            (5, 6),
            (0, 2),
            (6, 6),
            (0, 2),
            (7, 6),
            (0, 2),
        ]),
    );
    // Keyword 1 on A, C and D: it maps to class 5 (2 votes against 1), D is no labelled match.
    // Keyword 2 on B (class 6), keyword 3 on E (class 7) in the daemon's format (more
    // fields), keyword 4 on background only (unmatched).
    let daemon_line = "{\"stream\":0,\"keyword\":3,\"letters\":[1,2],\"start_frame\":34,\"end_frame\":40,\"start_ns\":1,\"end_ns\":2,\"event\":4,\"publish_ns\":3,\"decided_frame\":41}\n";
    let events = [
        event(1, 2, 8),
        event(2, 10, 16),
        event(1, 18, 23),
        event(1, 26, 32),
        daemon_line.to_string(),
        event(4, 40, 42),
    ]
    .concat();
    let e = write(dir.path(), "ev.jsonl", &events);
    let json = stdout_json(&articulate(&[
        "eval",
        "--events",
        &e,
        "--truth",
        &l,
        "--background",
        "0",
        "--json",
    ]));
    let any = &json["any_keyword"];
    assert_eq!(
        (any["events"].as_u64(), any["segments"].as_u64()),
        (Some(6), Some(5))
    );
    assert_eq!(any["matched"], 5);
    assert!((any["precision"].as_f64().unwrap() - 5.0 / 6.0).abs() < 1e-12);
    assert_eq!(any["recall"], 1.0);
    let lab = &json["labelled"];
    assert_eq!(lab["correct"], 4);
    assert!((lab["precision"].as_f64().unwrap() - 4.0 / 6.0).abs() < 1e-12);
    assert!((lab["recall"].as_f64().unwrap() - 4.0 / 5.0).abs() < 1e-12);
    let f = 2.0 * (4.0 / 6.0) * (4.0 / 5.0) / (4.0 / 6.0 + 4.0 / 5.0);
    assert!((lab["f"].as_f64().unwrap() - f).abs() < 1e-12);
    assert!((json["purity"].as_f64().unwrap() - 0.8).abs() < 1e-12);
    assert_eq!(
        (
            json["n_classes_covered"].as_u64(),
            json["n_classes"].as_u64()
        ),
        (Some(3), Some(3))
    );
    assert_eq!(
        (
            json["n_keywords"].as_u64(),
            json["n_keywords_mapped"].as_u64()
        ),
        (Some(4), Some(3))
    );
    assert_eq!(json["keywords_per_class"], 1.0);
    assert_eq!(json["classes"][0]["class"], 5);
    assert_eq!(json["classes"][0]["keywords"], serde_json::json!([1]));
    assert_eq!(json["classes"][1]["n_correct"], 1);
    assert_eq!(json["classes"][1]["n_runs"], 2);
    // Without a background its four runs are unit motions too (class 0), and keyword 4's
    // event [40, 42) now matches the last one exactly: class 0 is covered.
    let json = stdout_json(&articulate(&[
        "eval", "--events", &e, "--truth", &l, "--json",
    ]));
    assert_eq!(json["any_keyword"]["segments"], 11);
    assert_eq!(
        (
            json["n_classes"].as_u64(),
            json["n_classes_covered"].as_u64()
        ),
        (Some(4), Some(4))
    );
    // The table names both scores.
    let out = articulate(&["eval", "--events", &e, "--truth", &l, "--background", "0"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("any keyword") && text.contains("0.8333"),
        "{text}"
    );
    assert!(
        text.contains("labelled") && text.contains("purity 0.8000"),
        "{text}"
    );
    assert!(text.contains("classes covered 3 of 3"), "{text}");
}

#[test]
fn labelled_events_bad_input_is_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let l = write(
        dir.path(),
        "l.labels",
        &labels_of(&[(0, 2), (5, 6), (0, 2)]),
    );
    let fails = |events: &str, extra: &[&str]| -> String {
        let e = write(dir.path(), "ev.jsonl", events);
        let mut args = vec!["eval", "--events", &e, "--truth", &l];
        args.extend_from_slice(extra);
        let out = articulate(&args);
        assert_eq!(out.status.code(), Some(2), "{events}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: "), "{err}");
        err
    };
    let no_keyword = [
        event(1, 2, 8),
        "{\"start_frame\":2,\"end_frame\":8}\n".into(),
    ]
    .concat();
    let err = fails(&no_keyword, &[]);
    assert!(
        err.contains("ev.jsonl:2: the event has no keyword id"),
        "{err}"
    );
    // The labels cover frames 0..10.
    let err = fails(&event(1, 8, 11), &[]);
    assert!(
        err.contains("ev.jsonl:1: event [8, 11) ends after the 10 frames of"),
        "{err}"
    );
    assert!(err.contains("l.labels"), "{err}");
    let err = fails(
        &[event(1, 2, 8), "\n{\"start_frame\":2,".into()].concat(),
        &[],
    );
    assert!(
        err.contains("ev.jsonl:3: expected an event object"),
        "{err}"
    );
    let err = fails(&event(1, 2, 8), &["--truth", "missing.labels"]);
    assert!(
        err.contains("--events takes one --truth labels file, not 2"),
        "{err}"
    );
    let bad_labels = write(dir.path(), "bad.labels", "0\n5\nfive\n");
    let e = write(dir.path(), "ev.jsonl", &event(1, 2, 8));
    for (truth, needle) in [
        (
            bad_labels.as_str(),
            "bad.labels:3: expected one integer label per line",
        ),
        ("/nonexistent/x.labels", "cannot read /nonexistent/x.labels"),
    ] {
        let out = articulate(&["eval", "--events", &e, "--truth", truth]);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(err.contains(needle) && err.lines().count() == 1, "{err}");
    }
    // --background belongs to the labels file, and --truth-segments takes no --truth.
    let s = write(
        dir.path(),
        "s.json",
        r#"{"segments":[{"start":2,"end":8}]}"#,
    );
    for extra in [["--background", "0"], ["--truth", l.as_str()]] {
        let out = articulate(
            &[
                &["eval", "--events", &e, "--truth-segments", &s][..],
                &extra[..],
            ]
            .concat(),
        );
        assert_eq!(out.status.code(), Some(2));
    }
}

#[test]
fn words_boundary_and_token_scores() {
    let dir = tempfile::tempdir().unwrap();
    let g = write(dir.path(), "g.txt", "ab c de\nxy\n");
    let p = write(dir.path(), "p.txt", "ab cde\nx y\n");
    let json = stdout_json(&articulate(&[
        "eval",
        "--gold-words",
        &g,
        "--pred-words",
        &p,
        "--json",
    ]));
    assert_eq!(json["documents"], 2);
    assert_eq!(json["boundary"]["correct"], 1);
    assert!((json["boundary"]["f"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    assert!((json["token"]["precision"].as_f64().unwrap() - 0.25).abs() < 1e-12);
    let t = write(dir.path(), "t.txt", "10 7 | 14\n");
    let u = write(dir.path(), "u.txt", "10 7 | 14\n");
    let json = stdout_json(&articulate(&[
        "eval",
        "--gold-words",
        &t,
        "--pred-words",
        &u,
        "--words-format",
        "tokens",
        "--json",
    ]));
    assert_eq!(json["token"]["f"], 1.0);
    // Mixing kinds is an error.
    let out = articulate(&[
        "eval",
        "--gold-words",
        &g,
        "--pred-words",
        &p,
        "--truth",
        &g,
        "--pred",
        &p,
    ]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn segment_baselines_write_labels_that_eval_scores() {
    // Two well-separated regimes in 2-D, 60 frames each, alternating: every model finds them.
    let dir = tempfile::tempdir().unwrap();
    let mut csv = String::new();
    let mut truth = String::new();
    for t in 0..240 {
        let k = (t / 60) % 2;
        let wobble = ((t * 7919) % 13) as f64 / 13.0 - 0.5;
        let (x, y) = if k == 0 {
            (wobble, 1.0 - wobble)
        } else {
            (10.0 + wobble, -8.0 + wobble)
        };
        csv.push_str(&format!("{x},{y}\n"));
        truth.push_str(&format!("{k}\n"));
    }
    let data = write(dir.path(), "run.csv", &csv);
    let truth_dir = dir.path().join("truth");
    std::fs::create_dir_all(&truth_dir).unwrap();
    write(&truth_dir, "run.labels", &truth);
    for model in ["ml-hmm", "bayes-hmm", "sticky-hdp"] {
        let labels = dir.path().join(model);
        let out_json = dir.path().join(format!("{model}.json"));
        let out = articulate(&[
            "segment",
            &data,
            "--model",
            model,
            "--states",
            "2",
            "--truncation",
            "5",
            "--sweeps",
            "15",
            "--labels-dir",
            &labels.display().to_string(),
            "--out",
            &out_json.display().to_string(),
        ]);
        assert!(
            out.status.success(),
            "{model}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let result: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
        assert_eq!(result["kind"], model);
        assert_eq!(result["trace"].as_array().unwrap().len(), 15);
        assert!(result["trace"][14]["ln_lik"].as_f64().unwrap().is_finite());
        let json = stdout_json(&articulate(&[
            "eval",
            "--truth-dir",
            &truth_dir.display().to_string(),
            "--pred-dir",
            &labels.display().to_string(),
            "--json",
        ]));
        assert!(json["hamming"].as_f64().unwrap() < 0.05, "{model}: {json}");
    }
    // The report, with the true labels beneath; a truth file of the wrong length is an error.
    let report = dir.path().join("report.html");
    let truth_arg = truth_dir.display().to_string();
    let args = [
        "segment",
        &data,
        "--sweeps",
        "5",
        "--truncation",
        "5",
        "--report",
        report.to_str().unwrap(),
        "--truth-dir",
        &truth_arg,
    ];
    let out = articulate(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("Hamming"));
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(html.contains("<h3>run ") && html.contains("<title>true label 1"));
    write(&truth_dir, "run.labels", "0\n1\n");
    let out = articulate(&args);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("has 2 labels but"));
}

#[test]
fn words_scores_agree_with_chunk_score() {
    // Gold text with spaces; `chunk --strip-spaces --score` scores its own output against them.
    let dir = tempfile::tempdir().unwrap();
    let lexicon = ["ba", "dugo", "kip", "lamu", "se"];
    let mut text = String::new();
    for i in 0..60usize {
        let words: Vec<&str> = (0..2 + i % 4)
            .map(|j| lexicon[(i * 7 + j * 3) % 5])
            .collect();
        text.push_str(&words.join(" "));
        text.push('\n');
    }
    let gold = write(dir.path(), "gold.txt", &text);
    let pred = dir.path().join("pred.txt").display().to_string();
    let out = articulate(&[
        "chunk",
        &gold,
        "--strip-spaces",
        "--score",
        "--sweeps",
        "30",
        "--seed",
        "2",
        "--out",
        &pred,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    // "token    P 0.6066 R 0.6116 F 0.6091" and the same for "boundary".
    let f_of = |kind: &str| -> f64 {
        let line = stderr
            .lines()
            .find(|l| l.starts_with(kind))
            .expect("score line");
        line.split_whitespace().last().unwrap().parse().unwrap()
    };
    let json = stdout_json(&articulate(&[
        "eval",
        "--gold-words",
        &gold,
        "--pred-words",
        &pred,
        "--json",
    ]));
    for kind in ["token", "boundary"] {
        let ours = json[kind]["f"].as_f64().unwrap();
        assert!(
            (ours - f_of(kind)).abs() < 6e-5,
            "{kind}: eval {ours}, chunk {}",
            f_of(kind)
        );
    }
}
