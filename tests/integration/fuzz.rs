//! A property-based fuzz harness per parser (CSV, BVH, ASF, AMC, config): structured
//! generators of hostile files (extreme and non-finite numbers, huge counts, deep nesting,
//! wrong widths) and byte-level mutations of them. Every parser must return a result or a
//! one-line error, never panic, and what it accepts must keep the documented bounds.
//!
//! The run is seeded, so `cargo test` draws the same cases every time
//! (`ARTICULATE_FUZZ_CASES`, default 256 per parser, and `ARTICULATE_FUZZ_SEED`, default 0,
//! choose a longer or another run; docs/formats.md, "Limits").

use std::path::Path;

use articulate::config::{Config, MAX_INTERVAL, MAX_STATES, MAX_WINDOW_FRAMES, ReduceConfig};
use articulate::formats::{Features, FormatError, Motion, amc, asf, bvh, features, parse_csv};
use articulate::frame::{MAX_CHANNELS, MAX_JOINTS, rate_in_range};
use articulate::reduce::Projection;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{
    Config as RunConfig, RngAlgorithm, TestCaseError, TestRng, TestRunner,
};

/// The seeded runner: `ARTICULATE_FUZZ_CASES` cases (default 256) from
/// `ARTICULATE_FUZZ_SEED` (default 0), no failure files (a failure prints its input).
fn runner() -> TestRunner {
    let var = |name: &str, default: u64| {
        std::env::var(name)
            .ok()
            .map(|v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("{name}={v} is not a number"))
            })
            .unwrap_or(default)
    };
    let config = RunConfig {
        cases: var("ARTICULATE_FUZZ_CASES", 256) as u32,
        failure_persistence: None,
        ..RunConfig::default()
    };
    let mut seed = [0u8; 32];
    seed[..8].copy_from_slice(&var("ARTICULATE_FUZZ_SEED", 0).to_le_bytes());
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed))
}

/// Runs `test` on every case of `strategy`, panicking with the first failing input. `test`
/// says whether the parser accepted the case; the generators must reach both outcomes, or the
/// properties of accepted input would go unchecked.
fn fuzz<S: Strategy>(strategy: S, test: impl Fn(S::Value) -> Result<bool, TestCaseError>)
where
    S::Value: std::fmt::Debug,
{
    use std::sync::atomic::{AtomicUsize, Ordering};
    let (accepted, refused) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let counted = |value| {
        let ok = test(value)?;
        (if ok { &accepted } else { &refused }).fetch_add(1, Ordering::Relaxed);
        Ok(())
    };
    if let Err(e) = runner().run(&strategy, counted) {
        panic!("{e}");
    }
    let (accepted, refused) = (accepted.into_inner(), refused.into_inner());
    assert!(
        accepted > 0 && refused > 0,
        "{accepted} cases accepted, {refused} refused: the generator misses one outcome"
    );
}

/// A number as a file may spell it: ordinary, extreme, beyond f64, non-finite, not a number.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-1000i32..1000).prop_map(|v| (f64::from(v) / 8.0).to_string()),
        2 => any::<f64>().prop_map(|v| format!("{v:e}")),
        3 => prop::sample::select(vec![
            "0", "-0", "1e155", "-1e200", "1e300", "1.7976931348623157e308", "-1.7976931348623157e308",
            "1e-320", "1e400", "NaN", "inf", "-inf", "", "x", "9223372036854775807",
            "18446744073709551616", "1e18",
        ])
        .prop_map(str::to_string),
    ]
}

/// `text` with a few byte-level edits: a range deleted, a token or a line break inserted, a
/// line repeated.
fn mutated(text: String) -> impl Strategy<Value = String> {
    let edit = (any::<Index>(), any::<Index>(), 0..4u8, number());
    prop::collection::vec(edit, 0..4).prop_map(move |edits| {
        let mut bytes = text.clone().into_bytes();
        for (at, len, op, token) in edits {
            let i = at.index(bytes.len() + 1);
            match op {
                0 => {
                    let end = (i + len.index(16)).min(bytes.len());
                    bytes.drain(i..end);
                }
                1 => {
                    bytes.splice(i..i, token.bytes());
                }
                2 => {
                    bytes.insert(i, b'\n');
                }
                _ => {
                    let start = bytes[..i]
                        .iter()
                        .rposition(|&b| b == b'\n')
                        .map_or(0, |p| p + 1);
                    let end = bytes[i..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .map_or(bytes.len(), |p| i + p);
                    let line: Vec<u8> = bytes[start..end].to_vec();
                    bytes.splice(start..start, line.into_iter().chain([b'\n']));
                }
            }
        }
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

/// An error as the binary prints it must be one line.
fn one_line(e: &impl std::fmt::Display) -> Result<(), TestCaseError> {
    let text = e.to_string();
    prop_assert!(
        !text.contains('\n') && !text.is_empty(),
        "error of several lines: {text:?}"
    );
    Ok(())
}

/// What every accepted motion keeps, and its features: sizes within bounds, finite values.
fn check_motion(m: &Motion, path: &Path) -> Result<(), TestCaseError> {
    prop_assert!(m.joints.len() <= MAX_JOINTS);
    prop_assert!(m.n_raw() <= MAX_CHANNELS);
    prop_assert!(rate_in_range(m.frame_rate_hz), "rate {}", m.frame_rate_hz);
    prop_assert_eq!(m.values.len(), m.n_frames() * m.n_raw());
    prop_assert!(m.values.iter().all(|v| v.is_finite()));
    for f in [Features::Euler, Features::Quat, Features::Expmap] {
        match features::extract(m, f, true, &[], path) {
            Ok(x) => prop_assert!(x.values.iter().all(|v| v.is_finite()), "{f:?}"),
            Err(e) => one_line(&e)?,
        }
    }
    Ok(())
}

/// Checks an accepted value with `accepted`, a refusal for one line; true if accepted.
fn check_format<T>(
    result: Result<T, FormatError>,
    accepted: impl FnOnce(&T) -> Result<(), TestCaseError>,
) -> Result<bool, TestCaseError> {
    match result {
        Ok(v) => accepted(&v).map(|()| true),
        Err(e) => one_line(&e).map(|()| false),
    }
}

fn csv() -> impl Strategy<Value = String> {
    let width = 1..6usize;
    let rows = width.prop_flat_map(|w| {
        let n = prop_oneof![8 => Just(w), 1 => 1..8usize];
        let row = n.prop_flat_map(|n| prop::collection::vec(number(), n));
        (any::<bool>(), prop::collection::vec(row, 0..40))
    });
    rows.prop_map(|(header, rows)| {
        let mut text = String::new();
        if header {
            text.push_str("a,b.rx,c,d,e\n");
        }
        for r in rows {
            text.push_str(&r.join(","));
            text.push('\n');
        }
        text
    })
    .prop_flat_map(mutated)
}

#[test]
fn csv_parser_and_the_reduction_end_in_a_result_or_one_line_error() {
    let path = Path::new("f.csv");
    fuzz(csv(), |text| {
        Ok(match parse_csv(&text, path) {
            Ok(r) => {
                prop_assert!(r.n_dims <= MAX_CHANNELS);
                prop_assert_eq!(r.values.len(), r.n_frames() * r.n_dims);
                prop_assert!(r.values.iter().all(|v| v.is_finite()));
                for standardize in [true, false] {
                    let config = ReduceConfig {
                        standardize,
                        ..ReduceConfig::default()
                    };
                    match Projection::fit(&[&r.values], r.n_dims, &config) {
                        Ok(p) => {
                            let y = p.project(&r.values).unwrap();
                            prop_assert!(y.iter().all(|v| v.is_finite()), "{p:?}");
                        }
                        Err(e) => one_line(&e)?,
                    }
                }
                true
            }
            Err(e) => {
                one_line(&e)?;
                false
            }
        })
    });
}

/// A value of a frame: mostly ordinary, now and then hostile ([`number`]).
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        30 => (-3600i32..3600).prop_map(|v| (f64::from(v) / 10.0).to_string()),
        1 => number(),
    ]
}

/// A BVH file: a root with children (leaves with an end site, or chains, some nested past the
/// depth limit), its channels (now and then a bad name), the two headers (mostly right) and
/// frame lines (mostly of the right width), then a few byte-level edits.
fn bvh() -> impl Strategy<Value = String> {
    let channel = prop_oneof![
        40 => prop::sample::select(vec![
            "Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation",
        ]),
        1 => Just("Wrotation"),
    ];
    let joint = (
        prop::collection::vec(channel, 0..7),
        prop_oneof![8 => 0..4usize, 1 => 250..260usize],
    );
    let headers = (
        prop_oneof![12 => Just(None), 1 => number().prop_map(Some)],
        prop_oneof![12 => Just("0.01".to_string()), 1 => number()],
    );
    let frames = (1..6usize, prop_oneof![12 => Just(0usize), 1 => 1..3usize]);
    (
        prop::collection::vec(joint, 1..8),
        headers,
        frames,
        prop::collection::vec(value(), 64),
    )
        .prop_map(|(joints, (n_frames, frame_time), (frames, off), values)| {
            let mut text = String::from("HIERARCHY\n");
            let mut n_channels = 0;
            for (i, (channels, depth)) in joints.iter().enumerate() {
                text.push_str(if i == 0 {
                    "ROOT r\n{\n"
                } else {
                    "JOINT j\n{\n"
                });
                text.push_str(&format!("OFFSET 0 1 0\nCHANNELS {}", channels.len()));
                for c in channels {
                    text.push(' ');
                    text.push_str(c);
                }
                text.push('\n');
                n_channels += channels.len();
                if i > 0 {
                    // A child of the root: a chain `depth` deep, then an end site.
                    text.push_str(&"JOINT k\n{\nOFFSET 0 0 0\n".repeat(*depth));
                    text.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
                    text.push_str(&"}\n".repeat(depth + 1));
                }
            }
            text.push_str("}\n");
            let declared = n_frames.unwrap_or_else(|| frames.to_string());
            text.push_str(&format!(
                "MOTION\nFrames: {declared}\nFrame Time: {frame_time}\n"
            ));
            for t in 0..frames {
                // `off` values too few on the last line.
                let width = if t + 1 == frames {
                    n_channels.saturating_sub(off)
                } else {
                    n_channels
                };
                let cells: Vec<&str> = (0..width)
                    .map(|c| values[(t * 7 + c) % 64].as_str())
                    .collect();
                text.push_str(&cells.join(" "));
                text.push('\n');
            }
            text
        })
        .prop_flat_map(mutated)
}

#[test]
fn bvh_parser_ends_in_a_bounded_motion_or_one_line_error() {
    let path = Path::new("f.bvh");
    fuzz(bvh(), |text| {
        check_format(bvh::parse(&text, path), |m| check_motion(m, path))
    });
}

/// An ASF skeleton: units, the root's order, axis and orientation, and bones with dofs and
/// axes.
fn asf() -> impl Strategy<Value = String> {
    let dof = prop::sample::select(vec!["rx", "ry", "rz", "tx", "ty", "tz", "l", "bogus"]);
    let bone = (
        prop::collection::vec(dof.clone(), 0..4),
        number(),
        any::<bool>(),
    );
    (
        prop::sample::select(vec!["deg", "rad", "grad"]),
        prop::collection::vec(dof, 0..7),
        number(),
        prop::collection::vec(bone, 0..8),
    )
        .prop_map(|(unit, order, orientation, bones)| {
            let mut text = format!(
                ":version 1.10\n:units\n  angle {unit}\n:root\n  order {}\n  axis XYZ\n  orientation 0 {orientation} 0\n:bonedata\n",
                order.join(" ")
            );
            for (i, (dofs, axis, named)) in bones.iter().enumerate() {
                text.push_str("  begin\n");
                if *named {
                    text.push_str(&format!("    name b{i}\n"));
                }
                text.push_str(&format!("    axis 0 {axis} 0 XYZ\n"));
                if !dofs.is_empty() {
                    text.push_str(&format!("    dof {}\n", dofs.join(" ")));
                }
                text.push_str("  end\n");
            }
            text
        })
        .prop_flat_map(mutated)
}

#[test]
fn asf_parser_ends_in_a_bounded_skeleton_or_one_line_error() {
    fuzz(asf(), |text| {
        check_format(asf::parse(&text, Path::new("f.asf")), |s| {
            prop_assert!(!s.bones.is_empty() && s.bones.len() <= MAX_JOINTS);
            prop_assert!(s.bones.iter().map(|b| b.dofs.len()).sum::<usize>() <= 2 * MAX_CHANNELS);
            Ok(())
        })
    });
}

/// A skeleton of a root and two bones, for the AMC cases.
const SKELETON: &str = ":units\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n  axis XYZ\n:bonedata\n  begin\n    name a\n    dof rx ry\n  end\n  begin\n    name b\n    dof rz\n  end\n";

/// An AMC motion for [`SKELETON`]: frames numbered in sequence from 1 (or from near the ends
/// of i64, or a stray number), every bone with its values (now and then one missing, unknown
/// or of the wrong width), then a few byte-level edits.
fn amc() -> impl Strategy<Value = String> {
    let bones = prop_oneof![
        20 => Just(vec![("root", 6usize), ("a", 2), ("b", 1)]),
        1 => Just(vec![("root", 6), ("a", 2)]),
        1 => Just(vec![("root", 6), ("a", 2), ("b", 1), ("c", 1)]),
        1 => Just(vec![("root", 6), ("a", 3), ("b", 1)]),
    ];
    let frame = (
        prop_oneof![20 => Just(None), 1 => number().prop_map(Some)],
        bones,
    );
    (
        prop_oneof![8 => Just(1i64), 1 => Just(i64::MAX - 1), 1 => Just(i64::MIN)],
        prop::collection::vec(frame, 1..6),
        prop::collection::vec(value(), 64),
    )
        .prop_map(|(first, frames, values)| {
            let mut text = String::from(":FULLY-SPECIFIED\n:DEGREES\n");
            for (k, (number, bones)) in frames.iter().enumerate() {
                let n = number
                    .clone()
                    .unwrap_or_else(|| first.wrapping_add(k as i64).to_string());
                text.push_str(&format!("{n}\n"));
                for (b, (bone, n_values)) in bones.iter().enumerate() {
                    let cells: Vec<&str> = (0..*n_values)
                        .map(|v| values[(k * 11 + b * 3 + v) % 64].as_str())
                        .collect();
                    text.push_str(&format!("{bone} {}\n", cells.join(" ")));
                }
            }
            text
        })
        .prop_flat_map(mutated)
}

#[test]
fn amc_parser_ends_in_a_bounded_motion_or_one_line_error() {
    let skeleton = asf::parse(SKELETON, Path::new("s.asf")).unwrap();
    let path = Path::new("f.amc");
    fuzz(amc(), |text| {
        check_format(amc::parse(&text, path, &skeleton), |m| {
            check_motion(m, path)
        })
    });
}

/// A config file: a few keys of `config/default.toml` (or unknown ones) set to hostile values,
/// in their sections or out of them.
fn config() -> impl Strategy<Value = String> {
    let defaults: toml::Table = toml::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap(),
    )
    .unwrap();
    let mut keys: Vec<(String, String)> = Vec::new();
    for (section, table) in &defaults {
        for key in table.as_table().unwrap().keys() {
            keys.push((section.clone(), key.clone()));
        }
    }
    keys.push(("model".into(), "kapa".into()));
    let value = prop_oneof![
        4 => number(),
        1 => prop::sample::select(vec!["true", "\"x\"", "[]", "[1.0, inf]", "[60.0, 1e300]", "-9223372036854775808", "1e1000"])
            .prop_map(str::to_string),
        1 => (0u64..u64::MAX).prop_map(|v| v.to_string()),
    ];
    prop::collection::vec((prop::sample::select(keys), value), 1..4)
        .prop_map(|entries| {
            let mut text = String::new();
            for ((section, key), value) in entries {
                text.push_str(&format!("[{section}]\n{key} = {value}\n"));
            }
            text
        })
        .prop_flat_map(mutated)
}

#[test]
fn config_parser_ends_in_a_bounded_config_or_one_line_error() {
    fuzz(config(), |text| {
        Ok(match Config::from_toml_str(&text, Path::new("f.toml")) {
            Ok(c) => {
                let w = c.window_frames();
                for frames in [w.frames, w.fit, w.settle, w.tick, w.birth] {
                    prop_assert!(frames <= MAX_WINDOW_FRAMES);
                }
                prop_assert!(c.model.truncation <= MAX_STATES && c.baseline.states <= MAX_STATES);
                prop_assert!(c.daemon.stats_interval <= MAX_INTERVAL);
                prop_assert!(c.daemon.checkpoint_interval <= MAX_INTERVAL);
                prop_assert!(rate_in_range(c.keywords.frame_rate_hz));
                true
            }
            Err(e) => {
                one_line(&e)?;
                false
            }
        })
    });
}
