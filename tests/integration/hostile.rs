//! Hostile input, structured: huge declared sizes, extreme magnitudes, deep nesting,
//! non-finite and oversize numbers, for every reader and every numeric option. Each case runs
//! the real binary and expects the project's answer to bad input, one line `error: ...` and
//! exit 2 (or, where a value is legal, a run that ends cleanly), under a guard that kills a
//! run gone far too long. Regression tests of issue 13 ("no input that can crash, hang or
//! exhaust it", points 1 and 4): each case here panicked, aborted or hung before.

use std::fmt::Write as _;
use std::path::Path;

use super::common::write_file as write;
use super::common::{
    articulate_guarded, assert_no_failures, assert_one_line_error, ok_or_one_line_error,
    one_line_error,
};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// 120 frames of 3 channels in three runs (a tiny recording every command can fit quickly),
/// with `value` in column `column` (0-based) of frame 6 when given.
fn tiny_csv(outlier: Option<(usize, &str)>) -> String {
    let mut text = String::new();
    for t in 0..120 {
        let level = (t / 20) % 3;
        let row: Vec<String> = (0..3)
            .map(|c| match outlier {
                Some((column, v)) if t == 5 && c == column => v.to_string(),
                _ => format!("{}", level as f64 + 0.01 * ((t * 7 + c * 3) % 11) as f64),
            })
            .collect();
        writeln!(text, "{}", row.join(",")).unwrap();
    }
    text
}

/// A BVH file: a root and `depth - 1` joints nested in a chain, one Xrotation each (or
/// `root_channels` on the root), the given `Frames:` and `Frame Time:` headers, and `frames`
/// frame lines.
fn bvh(
    depth: usize,
    root_channels: usize,
    declared: &str,
    frame_time: &str,
    frames: usize,
) -> String {
    let mut text = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    write!(text, "CHANNELS {root_channels}").unwrap();
    text.push_str(&" Xrotation".repeat(root_channels));
    text.push('\n');
    for _ in 1..depth {
        text.push_str("JOINT j\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    }
    text.push_str(&"}\n".repeat(depth));
    write!(
        text,
        "MOTION\nFrames: {declared}\nFrame Time: {frame_time}\n"
    )
    .unwrap();
    let n_values = root_channels + depth - 1;
    let line = vec!["1"; n_values].join(" ");
    for _ in 0..frames {
        text.push_str(&line);
        text.push('\n');
    }
    text
}

#[test]
fn csv_extreme_magnitudes_fit_standardised_or_name_their_column() {
    let dir = tempfile::tempdir().unwrap();
    let raw = write(
        dir.path(),
        "raw.toml",
        "[reduce]\nstandardize = false\n[sampler]\nsweeps = 3\n",
    );
    let std = write(dir.path(), "std.toml", "[sampler]\nsweeps = 3\n");
    let out = dir.path().join("p.json");
    let run = |command: &str, csv: &Path, config: &Path| {
        let mut args = vec![command, s(csv), "--config", s(config)];
        if command == "fit" {
            args.extend(["--out", s(&out)]);
        }
        articulate_guarded(&args)
    };
    for value in ["1e155", "-1e200", "1e300", "8e307"] {
        let csv = write(dir.path(), "x.csv", &tiny_csv(Some((1, value))));
        for command in ["segment", "fit"] {
            // Standardised: the statistics are scaled before squaring, so the fit succeeds.
            let ok = run(command, &csv, &std);
            assert!(
                ok.status.success(),
                "{command} with {value} standardised: {}",
                String::from_utf8_lossy(&ok.stderr)
            );
            // On the raw scale the squared deviations overflow: an error naming the column.
            assert_one_line_error(
                &run(command, &csv, &raw),
                "column 2: values as large as",
                &format!("{command} with {value} raw"),
            );
        }
    }
    // Half the largest f64 away from the mean and more: refused even standardised.
    let csv = write(
        dir.path(),
        "x.csv",
        &tiny_csv(Some((0, "1.7976931348623157e308"))),
    );
    assert_one_line_error(
        &run("segment", &csv, &std),
        "column 1: values as large as 1.7976931348623157e308",
        "f64::MAX standardised",
    );
    // Values beyond f64 are not finite when read.
    let csv = write(dir.path(), "x.csv", &tiny_csv(Some((2, "1e400"))));
    assert_one_line_error(
        &articulate_guarded(&["segment", s(&csv)]),
        "x.csv:6: column 3: value is not finite (1e400)",
        "1e400",
    );
}

#[test]
fn csv_wider_than_the_channel_cap_is_refused_at_its_first_row() {
    let dir = tempfile::tempdir().unwrap();
    for (width, header) in [(1025, false), (2000, false), (9000, true)] {
        let mut text = String::new();
        if header {
            let names: Vec<String> = (0..width).map(|c| format!("c{c}")).collect();
            writeln!(text, "{}", names.join(",")).unwrap();
        }
        for t in 0..4 {
            let row: Vec<String> = (0..width).map(|c| ((t + c) % 5).to_string()).collect();
            writeln!(text, "{}", row.join(",")).unwrap();
        }
        let csv = write(dir.path(), "wide.csv", &text);
        for command in [
            vec!["segment", s(&csv)],
            vec!["convert", s(&csv), "--to", "csv"],
        ] {
            assert_one_line_error(
                &articulate_guarded(&command),
                &format!("wide.csv: {width} channels, more than the 1024 a recording may have"),
                &format!("{width} columns"),
            );
        }
    }
}

#[test]
fn bvh_huge_declarations_deep_nesting_and_bad_frame_times_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(String, String)> = vec![
        // Declared frame counts are checked against the frames read, never allocated.
        (
            bvh(1, 3, "1000000000000000000", "0.01", 1),
            "f.bvh:8: expected a whole number of frames below 2^53, found 1e18".into(),
        ),
        (
            bvh(1, 3, "1000000000000", "0.01", 1),
            "f.bvh:10: motion block truncated: 1000000000000 frames declared, 1 found".into(),
        ),
        (
            bvh(1, 3, "1e300", "0.01", 1),
            "f.bvh:8: expected a whole number of frames below 2^53, found 1e300".into(),
        ),
        (
            bvh(1, 3, "-1", "0.01", 1),
            "expected a whole number of frames below 2^53, found -1".into(),
        ),
        (
            bvh(1, 3, "2.5", "0.01", 1),
            "expected a whole number of frames below 2^53, found 2.5".into(),
        ),
        (
            bvh(1, 3, "inf", "0.01", 1),
            "expected number of frames, found \"inf\"".into(),
        ),
        // Frame times whose rate is outside [0.001, 100000] Hz.
        (
            bvh(1, 3, "1", "1e300", 1),
            "f.bvh:9: expected a frame time in [0.00001, 1000] seconds, found 1e300".into(),
        ),
        (
            bvh(1, 3, "1", "1e-300", 1),
            "expected a frame time in [0.00001, 1000] seconds, found 1e-300".into(),
        ),
        (
            bvh(1, 3, "1", "0", 1),
            "expected a frame time in [0.00001, 1000] seconds, found 0".into(),
        ),
        (
            bvh(1, 3, "1", "-0.01", 1),
            "expected a frame time in [0.00001, 1000] seconds, found -0.01".into(),
        ),
        (
            bvh(1, 3, "1", "inf", 1),
            "expected seconds per frame, found \"inf\"".into(),
        ),
        (
            bvh(1, 3, "1", "NaN", 1),
            "expected seconds per frame, found \"NaN\"".into(),
        ),
        // Nesting is followed without recursion and bounded.
        (
            bvh(100_000, 1, "1", "0.01", 1),
            "f.bvh:1026: more than 256 levels of nested joints".into(),
        ),
        (
            bvh(257, 1, "1", "0.01", 1),
            "more than 256 levels of nested joints".into(),
        ),
        // Channels: the cap, and a count no usize holds.
        (
            bvh(1, 1025, "1", "0.01", 1),
            "f.bvh:5: more than 1024 channels".into(),
        ),
        (
            bvh(200, 900, "1", "0.01", 1),
            "more than 1024 channels".into(),
        ),
        (
            bvh(1, 3, "1", "0.01", 1).replace("CHANNELS 3", "CHANNELS 18446744073709551616"),
            "f.bvh:5: expected a channel count, found \"18446744073709551616\"".into(),
        ),
    ];
    let mut failures = Vec::new();
    for (text, says) in &cases {
        let f = write(dir.path(), "f.bvh", text);
        if let Err(e) = one_line_error(
            &articulate_guarded(&["convert", s(&f), "--to", "csv"]),
            says,
        ) {
            failures.push(format!("{says}: {e}"));
        }
    }
    assert_no_failures(&failures);
    // More joints than the cap, as siblings (no nesting at all).
    let mut text = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    text.push_str(&"JOINT j\n{\nOFFSET 0 0 0\n}\n".repeat(1100));
    text.push_str("}\nMOTION\nFrames: 1\nFrame Time: 0.01\n\n");
    let f = write(dir.path(), "f.bvh", &text);
    assert_one_line_error(
        &articulate_guarded(&["convert", s(&f), "--to", "csv"]),
        "more than 1024 joints",
        "1100 joints",
    );
    // 903 channels are within the cap, but 301 quaternions are wider than it.
    let mut text = String::from(
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n",
    );
    text.push_str(
        &"JOINT j\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 0 1\n}\n}\n"
            .repeat(300),
    );
    text.push_str("}\nMOTION\nFrames: 1\nFrame Time: 0.01\n");
    text.push_str(&vec!["0"; 903].join(" "));
    text.push('\n');
    let f = write(dir.path(), "wide.bvh", &text);
    let euler = articulate_guarded(&["convert", s(&f), "--to", "csv", "--features", "euler"]);
    assert!(
        euler.status.success(),
        "{}",
        String::from_utf8_lossy(&euler.stderr)
    );
    assert_one_line_error(
        &articulate_guarded(&["convert", s(&f), "--to", "csv", "--features", "quat"]),
        "1204 channels, more than the 1024",
        "301 quaternions",
    );
    // At the limits the file reads: 256 levels, rates 0.001 and 100000 Hz.
    for text in [
        bvh(256, 1, "2", "0.01", 2),
        bvh(2, 3, "1", "1000", 1),
        bvh(2, 3, "1", "0.00001", 1),
    ] {
        let f = write(dir.path(), "ok.bvh", &text);
        let out = articulate_guarded(&["convert", s(&f), "--to", "csv", "--features", "euler"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn asf_amc_oversize_skeletons_and_frame_numbers_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let skeleton = |bones: usize, root_dofs: usize| {
        let mut text = String::from(":units\n  angle deg\n:root\n  order");
        text.push_str(&" rx".repeat(root_dofs));
        text.push_str("\n  axis XYZ\n:bonedata\n");
        for b in 0..bones {
            writeln!(text, "begin\n  name b{b}\n  dof rx\nend").unwrap();
        }
        text
    };
    let amc = |frames: &[&str], root_dofs: usize| {
        let mut text = String::from(":FULLY-SPECIFIED\n:DEGREES\n");
        for f in frames {
            writeln!(text, "{f}\nroot{}\nb0 1", " 1".repeat(root_dofs)).unwrap();
        }
        text
    };
    let cases = [
        (
            skeleton(1024, 3),
            amc(&["1"], 3),
            "s.asf:4102: more than 1024 bones",
        ),
        (
            skeleton(3, 1025),
            amc(&["1"], 3),
            "s.asf:4: more than 1024 dofs",
        ),
        (
            skeleton(3, 3),
            amc(&["9223372036854775807", "-9223372036854775808"], 3),
            "m.amc:6: expected frame number 9223372036854775808, found \"-9223372036854775808\"",
        ),
        (
            skeleton(3, 3),
            amc(&["1"], 3).replace("b0 1", "b0 1e400"),
            "m.amc:5: expected",
        ),
    ];
    for (asf, motion, says) in cases {
        let asf_path = write(dir.path(), "s.asf", &asf);
        let amc_path = write(dir.path(), "m.amc", &motion);
        assert_one_line_error(
            &articulate_guarded(&[
                "convert",
                s(&amc_path),
                "--asf",
                s(&asf_path),
                "--to",
                "csv",
            ]),
            says,
            says,
        );
    }
}

/// Hostile values for a key whose default is `default`: TOML spellings of non-finite,
/// negative and oversize numbers of its type (a number for keys that take `"auto"` or one).
fn hostile_values(default: &toml::Value) -> &'static [&'static str] {
    match default {
        toml::Value::Float(_) => &["inf", "-inf", "nan", "1e300", "-1e300", "1e-300"],
        toml::Value::String(s) if s == "auto" => {
            &["inf", "-inf", "nan", "1e300", "-1e300", "1e-300"]
        }
        toml::Value::Integer(_) => &["-1", "1000000000000000", "9223372036854775807"],
        toml::Value::Array(_) => &["[inf]", "[1e300]", "[-1.0]"],
        _ => &[],
    }
}

/// (key, value) pairs the config accepts by design: finite positive priors and temperatures
/// of any size, periods (a block move every 10^15 sweeps is never), a seed, a keyword count no
/// word reaches, and a memory that never forgets. Each must end cleanly: a success, or a
/// one-line error from the run itself (a fit such extremes make degenerate), never a crash or
/// a hang.
fn accepted(key: &str, value: &str) -> bool {
    let finite_positive = ["1e300", "1e-300"].contains(&value);
    let big_int = ["1000000000000000", "9223372036854775807"].contains(&value);
    match key {
        "model.mean_prior_scale"
        | "model.cov_prior_scale"
        | "model.d_s"
        | "model.d_f"
        | "model.alpha_kappa_shape"
        | "model.alpha_kappa_rate"
        | "model.gamma_shape"
        | "model.gamma_rate"
        | "model.rho_a"
        | "model.rho_b"
        | "model.cov_jitter"
        | "model.ar_prior_frames"
        | "model.ar_noise_scale"
        | "model.alpha"
        | "model.gamma"
        | "model.kappa"
        | "chunker.beta"
        | "chunker.beta_start"
        | "baseline.row_concentration"
        | "baseline.epsilon"
        | "keywords.tau_min_s" => finite_positive,
        "model.nu_offset" => value == "1e300",
        "model.emission_weight" | "model.state_duration_s" => value == "1e-300",
        "window.memory_half_life_s" => finite_positive || value == "inf",
        "window.tick_s"
        | "window.settle_s"
        | "window.birth_s"
        | "daemon.shutdown_linger_s"
        | "chunker.init_boundary_prob"
        | "keywords.r_tau"
        | "keywords.duration_trim"
        | "bouts.max_gap_ratio"
        | "bouts.min_run_s"
        | "bouts.min_period_s"
        | "bouts.min_autocorrelation"
        | "reduce.variance_kept" => value == "1e-300",
        "sampler.seed"
        | "chunker.block_every"
        | "chunker.stream_restart_every"
        | "keywords.min_count" => big_int,
        _ => false,
    }
}

#[test]
fn every_numeric_config_key_refuses_hostile_values_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let csv = write(dir.path(), "tiny.csv", &tiny_csv(None));
    let defaults: toml::Table = toml::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap(),
    )
    .unwrap();
    let mut n_cases = 0;
    let mut failures = Vec::new();
    for (section, keys) in &defaults {
        for (key, default) in keys.as_table().unwrap() {
            for value in hostile_values(default) {
                let name = format!("{section}.{key}");
                // Short runs: few sweeps, unless the sweeps are the key under test.
                let mut text = String::new();
                for (sec, fast) in [("sampler", "sweeps = 3"), ("chunker", "sweeps = 3")] {
                    if sec != section {
                        writeln!(text, "[{sec}]\n{fast}").unwrap();
                    }
                }
                writeln!(text, "[{section}]\n{key} = {value}").unwrap();
                if section == "sampler" && key != "sweeps" {
                    text.push_str("sweeps = 3\n");
                }
                if section == "chunker" && key != "sweeps" {
                    text.push_str("sweeps = 3\n");
                }
                let config = write(dir.path(), "case.toml", &text);
                let out = articulate_guarded(&["segment", s(&csv), "--config", s(&config)]);
                let result = if accepted(&name, value) {
                    ok_or_one_line_error(&out)
                } else {
                    // Named by its key (a range error) or by its line (a parse error).
                    let stderr = String::from_utf8_lossy(&out.stderr);
                    let says = if stderr.contains("invalid config value") {
                        name.clone()
                    } else {
                        format!("`{key} = {value}`")
                    };
                    one_line_error(&out, &says)
                };
                if let Err(e) = result {
                    failures.push(format!("{name} = {value}: {e}"));
                }
                n_cases += 1;
            }
        }
    }
    assert_no_failures(&failures);
    assert!(n_cases > 200, "{n_cases} cases");
}

#[test]
fn daemon_rings_beyond_physical_memory_are_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "d.toml",
        "[daemon]\nring_frames = 65536\nmax_streams = 65536\n[ipc]\nframes_service = \"articulate-it/hostile/never\"\n",
    );
    assert_one_line_error(
        &articulate_guarded(&["daemon", "--config", s(&config)]),
        "daemon.ring_frames = 65536: times daemon.max_streams frame slots",
        "2^32 ring slots",
    );
}

#[test]
fn every_numeric_option_refuses_non_finite_and_out_of_range_values() {
    let dir = tempfile::tempdir().unwrap();
    let csv = write(dir.path(), "tiny.csv", &tiny_csv(None));
    let file = s(&csv);
    let floats = ["inf", "-inf", "NaN", "1e300", "1e-300", "-1", "x"];
    let options: [(&[&str], &str, &[&str]); 8] = [
        (&["replay", file], "--speed", &floats),
        (&["replay", file], "--file-rate", &floats),
        (&["replay", file], "--rate", &floats),
        (
            &["replay", file],
            "--wait-s",
            &["inf", "NaN", "1e300", "-1", "86401"],
        ),
        (
            &["replay", file],
            "--linger-s",
            &["inf", "NaN", "1e300", "-1", "61"],
        ),
        (&["demo"], "--speed", &floats),
        (&["demo"], "--file-rate", &floats),
        (&["segment", file], "--rate", &floats),
    ];
    let mut failures = Vec::new();
    for (command, option, values) in options {
        for value in values {
            // `--option=value`, so a negative number is not taken for an option.
            let arg = format!("{option}={value}");
            let mut args = command.to_vec();
            args.push(&arg);
            if let Err(e) = one_line_error(&articulate_guarded(&args), &format!("for '{option} <"))
            {
                failures.push(format!("{args:?}: {e}"));
            }
        }
    }
    // Counts that become sizes go through the config's bounds.
    for (args, says) in [
        (
            vec!["segment", file, "--truncation", "100000"],
            "model.truncation = 100000",
        ),
        (
            vec!["segment", file, "--truncation", "100000000"],
            "model.truncation = 100000000",
        ),
        (
            vec![
                "segment",
                file,
                "--model",
                "bayes-hmm",
                "--states",
                "100000000",
            ],
            "baseline.states = 100000000",
        ),
        (
            vec!["segment", file, "--sweeps", "10000000"],
            "sampler.sweeps = 10000000",
        ),
        (
            vec!["segment", file, "--sweeps=-1"],
            "invalid value '-1' for '--sweeps <SWEEPS>'",
        ),
        (
            vec!["segment", file, "--truncation", "99999999999999999999"],
            "for '--truncation <TRUNCATION>'",
        ),
        (
            vec!["eval", "--min-rc", "inf"],
            "invalid value 'inf' for '--min-rc <R>'",
        ),
        (
            vec!["eval", "--min-rc=-0.5"],
            "invalid value '-0.5' for '--min-rc <R>'",
        ),
        (
            vec!["segment", file, "--no-such-option"],
            "unexpected argument '--no-such-option'",
        ),
        (
            vec!["replay", file, "--first-sequence", "18446744073709551615"],
            "--first-sequence 18446744073709551615: the recording's",
        ),
        (vec![], "no command given"),
    ] {
        if let Err(e) = one_line_error(&articulate_guarded(&args), says) {
            failures.push(format!("{args:?}: {e}"));
        }
    }
    assert_no_failures(&failures);
}
