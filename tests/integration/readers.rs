//! Motion-capture readers end to end: hand-written BVH and CMU ASF/AMC fixtures
//! (tests/fixtures/), the rotation features, and the `convert` command.

use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};
use std::process::Command;

use super::common::articulate;

use articulate::formats::Features;
use articulate::formats::ReadOptions;
use articulate::frame::Recording;
use glam::{DQuat, DVec3};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The 12 channels of the shared mocap6 CSVs, in their column order (as the data set's own
/// notes list them under "Dimensions").
const MOCAP6: [&str; 12] = [
    "root.ty",
    "lowerback.rx",
    "lowerback.ry",
    "upperneck.ry",
    "rhumerus.rz",
    "rradius.rx",
    "lhumerus.rz",
    "lradius.rx",
    "rtibia.rx",
    "rfoot.rx",
    "ltibia.rx",
    "lfoot.rx",
];

fn strings(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

fn euler(joints: &[&str]) -> ReadOptions {
    ReadOptions {
        joints: strings(joints),
        features: Features::Euler,
        ..ReadOptions::default()
    }
}

#[test]
fn amc_selection_yields_the_mocap6_columns_in_order_with_their_values() {
    // The selection given in another order: columns keep the AMC frame order, which is the
    // order of the mocap6 CSVs.
    let mut shuffled = MOCAP6;
    shuffled.reverse();
    shuffled.swap(0, 5);
    let r = Recording::read_with(&fixture("cmu/99_01.amc"), &euler(&shuffled)).unwrap();
    assert_eq!(r.channels.as_deref().unwrap(), &strings(&MOCAP6)[..]);
    assert_eq!((r.n_frames(), r.n_dims), (3, 12));
    assert_eq!(r.frame_rate_hz, Some(120.0));
    // The fixture's value of dof k (1-based) of the bone at position b of frame f is
    // ±(100 f + b + k / 10); read off the file by hand for frame 1:
    assert_eq!(
        r.frame(0),
        &[
            -100.2, -101.1, 101.2, 103.2, -105.3, 106.1, 108.3, -109.1, -111.1, 112.1, 114.1,
            -115.1
        ]
    );
    assert_eq!(
        r.frame(2),
        &[
            -300.2, -301.1, 301.2, 303.2, -305.3, 306.1, 308.3, -309.1, -311.1, 312.1, 314.1,
            -315.1
        ]
    );
    // The skeleton found beside the AMC (CMU naming: 99.asf for 99_01.amc) or given
    // explicitly reads the same.
    let explicit = ReadOptions {
        asf: Some(fixture("cmu/99.asf")),
        ..euler(&MOCAP6)
    };
    assert_eq!(
        Recording::read_with(&fixture("cmu/99_01.amc"), &explicit).unwrap(),
        r
    );
}

#[test]
fn amc_defaults_are_expmap_with_root_translation_and_rate_override() {
    let r = Recording::read(&fixture("cmu/99_01.amc")).unwrap();
    let ch = r.channels.as_deref().unwrap();
    // 16 bones with dofs: root translation (3) + 16 expmaps (3 each).
    assert_eq!(r.n_dims, 3 + 16 * 3);
    assert_eq!(
        &ch[..9],
        &strings(&[
            "root.tx",
            "root.ty",
            "root.tz",
            "root.ex",
            "root.ey",
            "root.ez",
            "lowerback.ex",
            "lowerback.ey",
            "lowerback.ez"
        ])[..]
    );
    // rradius: axis 0 0 -90 (C·x = -y), dof rx 106.1 degrees: 106.1 degrees about -y.
    let i = ch.iter().position(|c| c == "rradius.ex").unwrap();
    let e = DVec3::from_slice(&r.frame(0)[i..i + 3]);
    assert!(
        (e - DVec3::new(0.0, -106.1f64.to_radians(), 0.0)).length() < 1e-9,
        "{e:?}"
    );
    let options = ReadOptions {
        root_translation: false,
        rate_hz: Some(30.0),
        ..ReadOptions::default()
    };
    let r = Recording::read_with(&fixture("cmu/99_01.amc"), &options).unwrap();
    assert_eq!(r.n_dims, 16 * 3);
    assert_eq!(r.frame_rate_hz, Some(30.0));
}

#[test]
fn bvh_known_rotations_in_each_channel_order() {
    let r = Recording::read(&fixture("zxy.bvh")).unwrap();
    let ch = r.channels.as_deref().unwrap();
    assert_eq!(
        ch.join(","),
        "Hips.tx,Hips.ty,Hips.tz,Hips.ex,Hips.ey,Hips.ez,Spine.ex,Spine.ey,Spine.ez,\
         Head.ex,Head.ey,Head.ez,Knee.ex,Knee.ey,Knee.ez"
    );
    assert!((r.frame_rate_hz.unwrap() - 100.0).abs() < 1e-9);
    let rot = |t: usize, j: &str| {
        let i = ch.iter().position(|c| *c == format!("{j}.ex")).unwrap();
        DQuat::from_scaled_axis(DVec3::from_slice(&r.frame(t)[i..i + 3]))
    };
    let close = |a: DVec3, b: DVec3| (a - b).length() < 1e-9;
    // Hips, ZXY: Z 90, X 90, Y 0 = Rz·Rx: x→y, y→z, z→x.
    let q = rot(0, "Hips");
    assert!(close(q * DVec3::X, DVec3::Y) && close(q * DVec3::Y, DVec3::Z));
    // Spine, XYZ: X 90, Y 0, Z 90 = Rx·Rz: x→z, y→-x.
    let q = rot(0, "Spine");
    assert!(close(q * DVec3::X, DVec3::Z) && close(q * DVec3::Y, -DVec3::X));
    // Head, two dofs Z X: Z 45, X 30 = Rz(45)·Rx(30).
    let want = DQuat::from_rotation_z(PI / 4.0) * DQuat::from_rotation_x(PI / 6.0);
    let q = rot(0, "Head");
    for v in [DVec3::X, DVec3::Y, DVec3::Z] {
        assert!(close(q * v, want * v));
    }
    // Knee, one dof: 15, -15, 0.5 degrees about x.
    let i = ch.iter().position(|c| c == "Knee.ex").unwrap();
    let knee: Vec<f64> = (0..3).map(|t| r.frame(t)[i].to_degrees()).collect();
    assert!((knee[0] - 15.0).abs() < 1e-9 && (knee[1] + 15.0).abs() < 1e-9);
    assert!((knee[2] - 0.5).abs() < 1e-9);
    // Frame 3 of Hips: Z -30, X 20, Y 179.5 in the file's order.
    let want = DQuat::from_rotation_z((-30f64).to_radians())
        * DQuat::from_rotation_x(20f64.to_radians())
        * DQuat::from_rotation_y(179.5f64.to_radians());
    let q = rot(2, "Hips");
    for v in [DVec3::X, DVec3::Y, DVec3::Z] {
        assert!(close(q * v, want * v));
    }
}

/// A BVH of one joint turning steadily about y by `step` degrees per frame for `n` frames,
/// the angle written wrapped into (-180, 180] as capture software writes Euler channels.
fn spinning_bvh(dir: &Path, n: usize, step: f64) -> PathBuf {
    let mut text = String::from(
        "HIERARCHY\nROOT Spin\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  \
         End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\n",
    );
    text.push_str(&format!("Frames: {n}\nFrame Time: 0.01\n"));
    for t in 0..n {
        let mut a = t as f64 * step;
        while a > 180.0 {
            a -= 360.0;
        }
        text.push_str(&format!("0 0 {a}\n"));
    }
    let path = dir.join("spin.bvh");
    std::fs::write(&path, text).unwrap();
    path
}

fn max_step(r: &Recording) -> f64 {
    (1..r.n_frames())
        .map(|t| {
            r.frame(t)
                .iter()
                .zip(r.frame(t - 1))
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn wrap_through_180_degrees_is_continuous_in_quat_and_expmap_but_not_euler() {
    let dir = tempfile::tempdir().unwrap();
    // 0 to 355 degrees in 5 degree steps: the written angle jumps from 180 to -175.
    let path = spinning_bvh(dir.path(), 72, 5.0);
    let read = |features| {
        let options = ReadOptions {
            features,
            ..ReadOptions::default()
        };
        Recording::read_with(&path, &options).unwrap()
    };
    let e = read(Features::Euler);
    assert!(max_step(&e) > 300.0, "euler max step {}", max_step(&e));
    let x = read(Features::Expmap);
    let step = 5f64.to_radians();
    assert!(
        max_step(&x) < step + 1e-9,
        "expmap max step {}",
        max_step(&x)
    );
    // The angle about y keeps growing past pi: 355 degrees at the end.
    let last = x.frame(71);
    assert!((last[1] - 355f64.to_radians()).abs() < 1e-9, "{last:?}");
    assert!(last[1] > PI && last[1] < TAU);
    let q = read(Features::Quat);
    // Unit quaternions 5 degrees apart differ by 2 sin(5/4 degrees) ~ 0.0436.
    assert!(max_step(&q) < 0.05, "quat max step {}", max_step(&q));
    assert_eq!(
        q.channels.as_deref().unwrap(),
        &strings(&["Spin.qw", "Spin.qx", "Spin.qy", "Spin.qz"])[..]
    );
}

#[test]
fn convert_writes_the_feature_matrix_with_a_header() {
    let bvh = fixture("zxy.bvh");
    let out = articulate(&[
        "convert",
        bvh.to_str().unwrap(),
        "--to",
        "csv",
        "--features",
        "euler",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        "Hips.tx,Hips.ty,Hips.tz,Hips.rz,Hips.rx,Hips.ry,Spine.rx,Spine.ry,Spine.rz,Head.rz,Head.rx,Knee.rx\n\
         1.5,90,-2.25,90,90,0,90,0,90,45,30,15\n\
         1.75,90.5,-2.5,0,0,0,0,0,0,0,0,-15\n\
         2,91,-3,-30,20,179.5,10,-20,30,-45,-60,0.5\n"
    );

    // --out, default features: reading the CSV back gives exactly what the model sees.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("zxy.csv");
    let out = articulate(&[
        "convert",
        bvh.to_str().unwrap(),
        "--to",
        "csv",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success() && out.stdout.is_empty());
    let back = Recording::read(&csv).unwrap();
    let direct = Recording::read(&bvh).unwrap();
    assert_eq!(back.channels, direct.channels);
    assert_eq!(back.values, direct.values);

    // AMC with --asf and a mocap6-style selection.
    let amc = fixture("cmu/99_01.amc");
    let asf = fixture("cmu/99.asf");
    let out = articulate(&[
        "convert",
        amc.to_str().unwrap(),
        "--to",
        "csv",
        "--asf",
        asf.to_str().unwrap(),
        "--features",
        "euler",
        "--joints",
        &MOCAP6.join(","),
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().next().unwrap(), MOCAP6.join(","));
    assert_eq!(text.lines().count(), 4);
}

#[test]
fn convert_reports_malformed_input_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(fixture("zxy.bvh"))
        .unwrap()
        .replace("Frames: 3", "Frames: 4");
    let bad = dir.path().join("bad.bvh");
    std::fs::write(&bad, text).unwrap();
    let out = articulate(&["convert", bad.to_str().unwrap(), "--to", "csv"]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        String::from_utf8(out.stderr).unwrap(),
        format!(
            "error: {}:35: motion block truncated: 4 frames declared, 3 found\n",
            bad.display()
        )
    );
    let out = articulate(&[
        "convert",
        fixture("zxy.bvh").to_str().unwrap(),
        "--to",
        "csv",
        "--joints",
        "Hips,Neck",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        String::from_utf8(out.stderr).unwrap(),
        format!(
            "error: {}: no joint or channel named \"Neck\" (joints: Hips, Spine, Head, Knee)\n",
            fixture("zxy.bvh").display()
        )
    );
}

#[test]
fn csv_selection_uses_the_header_and_the_rate_override() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("h.csv");
    std::fs::write(&csv, "root.ty,knee.rx,knee.rz,hand\n1,2,3,4\n5,6,7,8\n").unwrap();
    let options = ReadOptions {
        joints: strings(&["hand", "knee.rz", "root"]),
        rate_hz: Some(60.0),
        ..ReadOptions::default()
    };
    let r = Recording::read_with(&csv, &options).unwrap();
    assert_eq!(
        r.channels.as_deref().unwrap(),
        &strings(&["root.ty", "knee.rz", "hand"])[..]
    );
    assert_eq!(r.values, [1.0, 3.0, 4.0, 5.0, 7.0, 8.0]);
    assert_eq!(r.frame_rate_hz, Some(60.0));
    // Without options a CSV reads as before: every column, no rate.
    let r = Recording::read(&csv).unwrap();
    assert_eq!((r.n_dims, r.frame_rate_hz), (4, None));

    let bare = dir.path().join("bare.csv");
    std::fs::write(&bare, "1,2\n").unwrap();
    let e = Recording::read_with(&bare, &options).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}: a joint selection needs a CSV header row naming the channels",
            bare.display()
        )
    );
    let bad_rate = ReadOptions {
        rate_hz: Some(0.0),
        ..ReadOptions::default()
    };
    let e = Recording::read_with(&csv, &bad_rate).unwrap_err();
    assert_eq!(e.to_string(), "frame rate 0 Hz: must be in [0.001, 100000]");
    for rate_hz in [1e-300, 1e300, f64::INFINITY, f64::NAN] {
        let options = ReadOptions {
            rate_hz: Some(rate_hz),
            ..ReadOptions::default()
        };
        assert!(Recording::read_with(&csv, &options).is_err(), "{rate_hz}");
    }
    let e = Recording::read(&dir.path().join("x.c3d")).unwrap_err();
    assert!(
        e.to_string()
            .ends_with("x.c3d: unknown input format (expected .csv, .bvh or .amc)")
    );
}

#[test]
fn read_all_with_rejects_recordings_of_different_widths() {
    let paths = [fixture("zxy.bvh"), fixture("cmu/99_01.amc")];
    let e = articulate::formats::read_all_with(&paths, &ReadOptions::default()).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}: 51 values per frame, but {} has 15; files sharing one model must agree",
            paths[1].display(),
            paths[0].display()
        )
    );
    let same = [fixture("zxy.bvh"), fixture("zxy.bvh")];
    let rs = articulate::formats::read_all_with(&same, &ReadOptions::default()).unwrap();
    assert_eq!(rs.len(), 2);
}

#[test]
fn convert_to_a_reader_that_stops_early_exits_0() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    // 100000 rows of output: far more than a pipe buffer holds, so the writer must meet the
    // closed pipe.
    let path = spinning_bvh(dir.path(), 100_000, 0.01);
    let mut child = Command::new(env!("CARGO_BIN_EXE_articulate"))
        .args(["convert", path.to_str().unwrap(), "--to", "csv"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut header = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut header)
        .unwrap();
    assert_eq!(header, "Spin.ex,Spin.ey,Spin.ez\n");
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).as_ref()
        ),
        (Some(0), "")
    );
}

/// Issue 7: `fit` reads BVH/AMC too, with the same input options as `segment`.
#[test]
fn fit_reads_bvh_with_joint_selection_and_features() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("proj.json");
    let root = first_joint_of(&fixture("zxy.bvh"));
    let o = Command::new(env!("CARGO_BIN_EXE_articulate"))
        .args([
            "fit",
            fixture("zxy.bvh").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--features",
            "quat",
            "--joints",
            &root,
            "--root-translation",
            "false",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // One joint as a quaternion without its translation: 4 channels in.
    assert_eq!(p["dims_in"], 4, "{p}");
}

fn first_joint_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("ROOT"))
        .unwrap();
    line.split_whitespace().nth(1).unwrap().to_string()
}
