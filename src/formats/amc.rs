//! CMU / Acclaim AMC motions: optional `:FULLY-SPECIFIED` and `:DEGREES` / `:RADIANS` header
//! lines, then frames: a frame number alone on a line, followed by one line per bone with dofs,
//! `name v1 v2 ...`, the values in the order of the bone's ASF `dof` (the root's `order`).
//!
//! AMC files carry no frame rate; CMU captured at 120 Hz, the default ([`DEFAULT_RATE_HZ`]).
//! The bones are taken in the order of the first frame (CMU: root, lowerback, upperback, ...);
//! every later frame must give the same bones, in any order.

use std::path::{Path, PathBuf};

use super::asf::{self, Skeleton};
use super::features::{Joint, Motion};
use super::{FormatError, number, quoted, read_text};

/// The frame rate of AMC files, which do not state one (the CMU database: 120 Hz).
pub const DEFAULT_RATE_HZ: f64 = 120.0;

/// Reads an AMC file with its skeleton: `asf`, or the one found beside it ([`find_skeleton`]).
pub fn read(path: &Path, asf: Option<&Path>) -> Result<Motion, FormatError> {
    let asf = match asf {
        Some(a) => a.to_path_buf(),
        None => find_skeleton(path)?,
    };
    let skeleton = asf::read(&asf)?;
    parse(&read_text(path)?, path, &skeleton)
}

/// The ASF beside an AMC file: `<stem>.asf`, then `<subject>.asf` for CMU names
/// `<subject>_<trial>.amc`, then the only `.asf` in the directory.
pub fn find_skeleton(amc: &Path) -> Result<PathBuf, FormatError> {
    let dir = amc.parent().unwrap_or(Path::new(""));
    let stem = amc.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let mut tried = vec![dir.join(format!("{stem}.asf"))];
    if let Some((subject, _)) = stem.split_once('_') {
        tried.push(dir.join(format!("{subject}.asf")));
    }
    if let Some(found) = tried.iter().find(|p| p.is_file()) {
        return Ok(found.clone());
    }
    let listing = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let mut others: Vec<PathBuf> = std::fs::read_dir(listing)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| e.eq_ignore_ascii_case("asf"))
                })
                .collect()
        })
        .unwrap_or_default();
    others.sort();
    if others.len() == 1 {
        return Ok(others.remove(0));
    }
    let mut tried: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    tried.push(format!(
        "a single .asf in {} ({} there)",
        listing.display(),
        others.len()
    ));
    Err(FormatError::NoSkeleton {
        amc: amc.to_path_buf(),
        tried: tried.join(", "),
    })
}

/// Parses AMC text against its skeleton (`path` names the source in errors).
pub fn parse(text: &str, path: &Path, skeleton: &Skeleton) -> Result<Motion, FormatError> {
    let mut angle_to_rad = skeleton.angle_to_rad;
    // Bone indices into the skeleton, in the first frame's order.
    let mut order: Vec<usize> = Vec::new();
    let mut first_frame_done = false;
    // The number of the frame being read, and each bone's values by position in `order`.
    let mut frame: Option<i64> = None;
    let mut row: Vec<Option<Vec<f64>>> = Vec::new();
    let mut values = Vec::new();
    let mut n_frames = 0usize;
    let mut last_line = 0;
    // Where a line of frame `frame` is read.
    let at = |line: usize, frame: i64| BoneAt {
        skeleton,
        path,
        line,
        frame,
    };

    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        // The last line of the frame before, should this line begin a new one.
        let previous = std::mem::replace(&mut last_line, line);
        if let Some(keyword) = l.strip_prefix(':') {
            match keyword.to_ascii_uppercase().as_str() {
                "DEGREES" => angle_to_rad = std::f64::consts::PI / 180.0,
                "RADIANS" => angle_to_rad = 1.0,
                _ => {}
            }
            continue;
        }
        let cells: Vec<&str> = l.split_whitespace().collect();
        if cells.len() == 1
            && let Ok(n) = cells[0].parse::<i64>()
        {
            if let Some(prev) = frame {
                // i64::MAX has no successor: any number after it is out of sequence.
                if prev.checked_add(1) != Some(n) {
                    return Err(FormatError::Syntax {
                        path: path.to_path_buf(),
                        line,
                        expected: format!("frame number {}", i128::from(prev) + 1),
                        found: quoted(l),
                    });
                }
                finish_frame(at(previous, prev), &order, &mut row, &mut values)?;
                first_frame_done = true;
                n_frames += 1;
            }
            frame = Some(n);
            continue;
        }
        let Some(frame_no) = frame else {
            return Err(FormatError::Syntax {
                path: path.to_path_buf(),
                line,
                expected: "a frame number".into(),
                found: quoted(l),
            });
        };
        bone_line(
            &cells,
            at(line, frame_no),
            first_frame_done,
            &mut order,
            &mut row,
        )?;
    }
    if let Some(number) = frame {
        finish_frame(at(last_line, number), &order, &mut row, &mut values)?;
        n_frames += 1;
    }
    if n_frames == 0 || order.is_empty() {
        return Err(FormatError::Empty {
            path: path.to_path_buf(),
        });
    }
    let joints = motion_joints(&order, skeleton);
    Ok(Motion {
        joints,
        values,
        angle_to_rad,
        frame_rate_hz: DEFAULT_RATE_HZ,
    })
}

/// The joints of an AMC motion: the skeleton's bones at `order` (indices into
/// `skeleton.bones`, in the first frame's order); bone 0 is the root.
fn motion_joints(order: &[usize], skeleton: &Skeleton) -> Vec<Joint> {
    order
        .iter()
        .map(|&b| {
            let bone = &skeleton.bones[b];
            Joint {
                name: bone.name.clone(),
                is_root: b == 0,
                dofs: bone.dofs.clone(),
                composition: asf::COMPOSITION,
                axis: bone.axis,
            }
        })
        .collect()
}

/// Ends frame `at.frame`, whose last line is `at.line`: the values of every bone in `row` (by
/// position in `order`) are appended to `values`, each slot taken, ready for the next frame.
/// A bone of the first frame that this frame did not give is an error.
fn finish_frame(
    at: BoneAt<'_>,
    order: &[usize],
    row: &mut [Option<Vec<f64>>],
    values: &mut Vec<f64>,
) -> Result<(), FormatError> {
    let BoneAt {
        skeleton,
        path,
        line,
        frame: number,
    } = at;
    for (slot, &b) in row.iter_mut().zip(order) {
        match slot.take() {
            Some(v) => values.extend(v),
            None => {
                return Err(FormatError::MissingBone {
                    path: path.to_path_buf(),
                    line,
                    frame: number,
                    bone: skeleton.bones[b].name.clone(),
                });
            }
        }
    }
    Ok(())
}

/// Where a line of an AMC frame is read: the skeleton, the file, its line and the frame.
struct BoneAt<'a> {
    skeleton: &'a Skeleton,
    path: &'a Path,
    line: usize,
    frame: i64,
}

/// One bone line (`cells`: the bone's name and its values) of a frame: its values checked
/// against the skeleton and placed in the frame's `row` (the first frame also fixes the bones'
/// `order`).
fn bone_line(
    cells: &[&str],
    at: BoneAt<'_>,
    first_frame_done: bool,
    order: &mut Vec<usize>,
    row: &mut Vec<Option<Vec<f64>>>,
) -> Result<(), FormatError> {
    let BoneAt {
        skeleton,
        path,
        line,
        frame: frame_no,
    } = at;
    let name = cells[0];
    let Some(b) = skeleton.bones.iter().position(|b| b.name == name) else {
        return Err(FormatError::Bone {
            path: path.to_path_buf(),
            line,
            bone: name.into(),
            problem: "is not in the ASF skeleton".into(),
        });
    };
    let bone = &skeleton.bones[b];
    let n_values = cells.len() - 1;
    if n_values != bone.dofs.len() {
        return Err(FormatError::ValueCount {
            path: path.to_path_buf(),
            line,
            what: format!("the dofs of bone {name} in the ASF"),
            expected: bone.dofs.len(),
            found: n_values,
        });
    }
    let v = cells[1..]
        .iter()
        .enumerate()
        .map(|(j, c)| {
            number(
                c,
                path,
                line,
                &format!("a number (value {} of {name})", j + 1),
            )
        })
        .collect::<Result<Vec<f64>, _>>()?;
    let duplicate = || FormatError::Bone {
        path: path.to_path_buf(),
        line,
        bone: name.into(),
        problem: format!("appears twice in frame {frame_no}"),
    };
    if first_frame_done {
        let Some(slot) = order.iter().position(|&o| o == b) else {
            return Err(FormatError::Bone {
                path: path.to_path_buf(),
                line,
                bone: name.into(),
                problem: "is not in the first frame".into(),
            });
        };
        if row[slot].is_some() {
            return Err(duplicate());
        }
        row[slot] = Some(v);
    } else {
        if order.contains(&b) {
            return Err(duplicate());
        }
        order.push(b);
        row.push(Some(v));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::asf::tests::SMALL;
    use crate::formats::features::{Features, extract, joint_rotation};
    use glam::DVec3;
    use std::f64::consts::FRAC_PI_2;

    const MOTION: &str = "# hand written
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
knee 90
ankle 90 90
2
root 4 5 6 0 0 0
ankle 0 30
knee -45
";

    fn skeleton() -> Skeleton {
        asf::parse(SMALL, Path::new("s.asf")).unwrap()
    }

    fn p() -> &'static Path {
        Path::new("t.amc")
    }

    #[test]
    fn reads_frames_in_first_frame_bone_order() {
        let m = parse(MOTION, p(), &skeleton()).unwrap();
        let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["root", "knee", "ankle"]);
        assert_eq!(m.n_frames(), 2);
        assert_eq!(m.frame_rate_hz, 120.0);
        // Frame 2 lists ankle before knee; values land in the first frame's order.
        assert_eq!(
            &m.values[9..],
            &[4.0, 5.0, 6.0, 0.0, 0.0, 0.0, -45.0, 0.0, 30.0]
        );
        let f = extract(&m, Features::Euler, true, &[], p()).unwrap();
        assert_eq!(
            f.channels.join(","),
            "root.tx,root.ty,root.tz,root.rx,root.ry,root.rz,knee.rx,ankle.rz,ankle.rx"
        );
        let f = extract(&m, Features::Expmap, false, &[], p()).unwrap();
        assert_eq!(
            f.channels.join(","),
            "root.ex,root.ey,root.ez,knee.ex,knee.ey,knee.ez,ankle.ex,ankle.ey,ankle.ez"
        );
    }

    #[test]
    fn known_rotations_follow_axis_and_dof_order() {
        let m = parse(MOTION, p(), &skeleton()).unwrap();
        let d = m.angle_to_rad;
        // knee: axis 90 0 90 ZYX, so C = Rx(90)·Rz(90) and C·x = z; rx 90 turns 90 degrees
        // about z in the rest axes.
        let q = joint_rotation(&m.joints[1], &m.values[6..7], d);
        let e = q.to_scaled_axis();
        assert!(
            (e - DVec3::new(0.0, 0.0, FRAC_PI_2)).length() < 1e-12,
            "{e:?}"
        );
        // ankle: dof rz rx, both 90, the first listed first: M = Rx·Rz: x→z, y→-x, z→-y.
        let q = joint_rotation(&m.joints[2], &m.values[7..9], d);
        assert!(
            (q * DVec3::X - DVec3::Z).length() < 1e-12,
            "{:?}",
            q * DVec3::X
        );
        assert!((q * DVec3::Y + DVec3::X).length() < 1e-12);
        assert!((q * DVec3::Z + DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn radians_header_changes_the_angle_unit() {
        let text = MOTION
            .replace(":DEGREES", ":RADIANS")
            .replace("knee 90", "knee 1.5707963267948966");
        let m = parse(&text, p(), &skeleton()).unwrap();
        let q = joint_rotation(&m.joints[1], &m.values[6..7], m.angle_to_rad);
        assert!((q.to_scaled_axis() - DVec3::new(0.0, 0.0, FRAC_PI_2)).length() < 1e-12);
    }

    fn err(text: &str) -> String {
        parse(text, p(), &skeleton()).unwrap_err().to_string()
    }

    #[test]
    fn malformed_motions_give_exact_errors() {
        assert_eq!(
            err(MOTION.trim_end().strip_suffix("knee -45").unwrap()),
            "t.amc:10: frame 2 lacks bone knee (every frame must give every bone)"
        );
        // The frame's end is its last line, not the blank or comment lines after it.
        assert_eq!(
            err(&MOTION.replace(
                "knee -45\n",
                "\n# gap\n3\nroot 0 0 0 0 0 0\nknee 1\nankle 1 1\n"
            )),
            "t.amc:10: frame 2 lacks bone knee (every frame must give every bone)"
        );
        assert_eq!(
            err(&format!(
                "{MOTION}\n# note\n3\nroot 1 1 1 0 0 0\nknee 1\n\n"
            )),
            "t.amc:16: frame 3 lacks bone ankle (every frame must give every bone)"
        );
        assert_eq!(
            err(&MOTION.replace("ankle 0 30", "ankle 0")),
            "t.amc:10: expected 2 values (the dofs of bone ankle in the ASF), found 1"
        );
        assert_eq!(
            err(&MOTION.replace("knee -45", "knee minus45")),
            "t.amc:11: expected a number (value 1 of knee), found \"minus45\""
        );
        assert_eq!(
            err(&MOTION.replace("knee -45", "elbow -45")),
            "t.amc:11: bone \"elbow\" is not in the ASF skeleton"
        );
        assert_eq!(
            err(&MOTION.replace("knee -45", "ankle -45 0")),
            "t.amc:11: bone \"ankle\" appears twice in frame 2"
        );
        assert_eq!(
            err(&MOTION.replace("\n2\n", "\n3\n")),
            "t.amc:8: expected frame number 2, found \"3\""
        );
        assert_eq!(
            err(&MOTION.replace("\n1\n", "\n")),
            "t.amc:4: expected a frame number, found \"root 1 2 3 0 0 0\""
        );
        assert_eq!(err(":FULLY-SPECIFIED\n"), "t.amc: no frames");
    }

    #[test]
    fn missing_skeleton_names_what_was_looked_for() {
        let dir = tempfile::tempdir().unwrap();
        let amc = dir.path().join("07_02.amc");
        std::fs::write(&amc, MOTION).unwrap();
        let e = read(&amc, None).unwrap_err().to_string();
        let d = dir.path().display();
        assert_eq!(
            e,
            format!(
                "{d}/07_02.amc: no ASF skeleton found (looked for {d}/07_02.asf, {d}/07.asf, \
                 a single .asf in {d} (0 there)); give one with --asf FILE"
            )
        );
        // The subject's skeleton beside it is found.
        std::fs::write(dir.path().join("07.asf"), SMALL).unwrap();
        assert_eq!(read(&amc, None).unwrap().n_frames(), 2);
        assert_eq!(find_skeleton(&amc).unwrap(), dir.path().join("07.asf"));
    }
}
