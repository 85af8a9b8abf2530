//! BVH (Biovision hierarchy): a `HIERARCHY` of joints, each with an `OFFSET` and a
//! `CHANNELS n ...` line naming its degrees of freedom in order, `End Site`s without channels,
//! then a `MOTION` block: `Frames: T`, `Frame Time: seconds`, and T lines of values, one per
//! channel in hierarchy order.
//!
//! Rotation channels compose in their listed order, intrinsically (`Zrotation Xrotation
//! Yrotation` is Rz·Rx·Ry, see [`Composition::Intrinsic`]); angles are degrees. The frame
//! rate is 1 / `Frame Time`.

use std::path::Path;

use glam::DQuat;

use super::features::{Axis, Composition, Dof, Joint, Motion};
use super::{FormatError, number, quoted, read_text, shown};
use crate::frame::{MAX_CHANNELS, MAX_DEPTH, MAX_JOINTS, MAX_RATE_HZ, MIN_RATE_HZ};

/// Reads a BVH file.
pub fn read(path: &Path) -> Result<Motion, FormatError> {
    parse(&read_text(path)?, path)
}

/// A token with its 1-based line.
#[derive(Clone, Copy)]
struct Token<'a> {
    text: &'a str,
    line: usize,
}

struct Tokens<'a> {
    tokens: Vec<Token<'a>>,
    pos: usize,
    path: &'a Path,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn syntax(&self, line: usize, expected: &str, found: String) -> FormatError {
        FormatError::Syntax {
            path: self.path.to_path_buf(),
            line,
            expected: expected.to_string(),
            found,
        }
    }

    fn next(&mut self, expected: &str) -> Result<Token<'a>, FormatError> {
        match self.tokens.get(self.pos) {
            Some(t) => {
                self.pos += 1;
                Ok(*t)
            }
            None => Err(self.syntax(self.last_line, expected, "end of file".into())),
        }
    }

    fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.pos).copied()
    }

    fn expect(&mut self, word: &str) -> Result<Token<'a>, FormatError> {
        let t = self.next(&quoted(word))?;
        if t.text.eq_ignore_ascii_case(word) {
            Ok(t)
        } else {
            Err(self.syntax(t.line, &quoted(word), quoted(t.text)))
        }
    }

    /// The rest of the tokens on `line`.
    fn rest_of_line(&mut self, line: usize) -> Vec<Token<'a>> {
        let mut out = Vec::new();
        while let Some(t) = self.peek() {
            if t.line != line {
                break;
            }
            out.push(t);
            self.pos += 1;
        }
        out
    }

    fn too_many(&self, line: usize, what: &'static str, limit: usize) -> FormatError {
        FormatError::too_many(self.path, line, what, limit)
    }

    fn number(&mut self, what: &str) -> Result<f64, FormatError> {
        let t = self.next(what)?;
        number(t.text, self.path, t.line, what)
    }
}

fn channel(name: &str) -> Option<Dof> {
    let lower = name.to_ascii_lowercase();
    let mut chars = lower.chars();
    let axis = Axis::from_letter(chars.next()?)?;
    match chars.as_str() {
        "position" => Some(Dof::Translation(axis)),
        "rotation" => Some(Dof::Rotation(axis)),
        _ => None,
    }
}

/// Parses BVH text (`path` names the source in errors).
pub fn parse(text: &str, path: &Path) -> Result<Motion, FormatError> {
    let lines: Vec<&str> = text.lines().collect();
    let (joints, motion_line) = hierarchy_section(&lines, path)?;
    let n_raw: usize = joints.iter().map(|j: &Joint| j.dofs.len()).sum();
    let (values, frame_time) = motion_section(&lines, motion_line, n_raw, path)?;
    Ok(Motion {
        joints,
        values,
        angle_to_rad: std::f64::consts::PI / 180.0,
        frame_rate_hz: 1.0 / frame_time,
    })
}

/// The `HIERARCHY` section of `lines`: its joints in hierarchy order, and the index of the
/// `MOTION` line that must follow the root joint.
fn hierarchy_section(lines: &[&str], path: &Path) -> Result<(Vec<Joint>, usize), FormatError> {
    // The hierarchy is tokenised up to the MOTION line; the motion block is read line by line.
    let motion_line = lines
        .iter()
        .position(|l| l.trim().eq_ignore_ascii_case("motion"));
    let hierarchy_end = motion_line.unwrap_or(lines.len());
    let tokens: Vec<Token> = lines[..hierarchy_end]
        .iter()
        .enumerate()
        .flat_map(|(i, l)| {
            l.split_whitespace()
                .map(move |text| Token { text, line: i + 1 })
        })
        .collect();
    let mut tk = Tokens {
        tokens,
        pos: 0,
        path,
        last_line: hierarchy_end.max(1),
    };
    tk.expect("HIERARCHY")?;
    let root = tk.expect("ROOT")?;
    let joints = parse_joints(&mut tk, root.line)?;
    if let Some(t) = tk.peek() {
        return Err(tk.syntax(t.line, "\"MOTION\"", quoted(t.text)));
    }
    let Some(motion_line) = motion_line else {
        return Err(tk.syntax(lines.len().max(1), "\"MOTION\"", "end of file".into()));
    };
    Ok((joints, motion_line))
}

/// The `MOTION` section after the line at index `motion_line`: the `Frames:` and `Frame Time:`
/// headers, then the frames of `n_raw` values each. Returns the values, frame after frame, and
/// the frame time in seconds.
fn motion_section(
    lines: &[&str],
    motion_line: usize,
    n_raw: usize,
    path: &Path,
) -> Result<(Vec<f64>, f64), FormatError> {
    let mut rest = lines
        .iter()
        .enumerate()
        .skip(motion_line + 1)
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let last_line = lines.len();
    let (line, frames) = motion_header(&mut rest, "Frames:", "number of frames", path, last_line)?;
    // Below 2^53 every whole number is exact; the count only checks the frames read against it.
    if !(0.0..9_007_199_254_740_992.0).contains(&frames) || frames.fract() != 0.0 {
        return Err(FormatError::Syntax {
            path: path.to_path_buf(),
            line,
            expected: "a whole number of frames below 2^53".into(),
            found: shown(frames),
        });
    }
    let frames = frames as usize;
    let (line, frame_time) = motion_header(
        &mut rest,
        "Frame Time:",
        "seconds per frame",
        path,
        last_line,
    )?;
    // The rate, 1 / frame time, in [MIN_RATE_HZ, MAX_RATE_HZ].
    if !(1.0 / MAX_RATE_HZ..=1.0 / MIN_RATE_HZ).contains(&frame_time) {
        return Err(FormatError::Syntax {
            path: path.to_path_buf(),
            line,
            expected: "a frame time in [0.00001, 1000] seconds".into(),
            found: shown(frame_time),
        });
    }
    let values = frame_values(rest, frames, n_raw, path, last_line)?;
    Ok((values, frame_time))
}

/// The next non-empty line of `rest`, which must be `key` followed by a number (`what`, in
/// errors): its 1-based line and the number. `last_line` is the file's last line, named when
/// the file ends first.
fn motion_header(
    rest: &mut dyn Iterator<Item = (usize, &str)>,
    key: &str,
    what: &str,
    path: &Path,
    last_line: usize,
) -> Result<(usize, f64), FormatError> {
    let Some((line, l)) = rest.next() else {
        return Err(FormatError::Syntax {
            path: path.to_path_buf(),
            line: last_line,
            expected: format!("\"{key} <{what}>\""),
            found: "end of file".into(),
        });
    };
    let value = l
        .get(..key.len())
        .filter(|k| k.eq_ignore_ascii_case(key))
        .map(|_| l[key.len()..].trim())
        .ok_or_else(|| FormatError::Syntax {
            path: path.to_path_buf(),
            line,
            expected: format!("\"{key} <{what}>\""),
            found: quoted(l),
        })?;
    Ok((line, number(value, path, line, what)?))
}

/// The frame lines (`rest`: 1-based line and trimmed text, empty lines left out): exactly
/// `frames` of them, each with `n_raw` values, which are returned frame after frame.
/// `last_line` is the file's last line, named when frames are missing. Nothing is allocated
/// from the declared count: the values grow with the lines there are.
fn frame_values<'a>(
    rest: impl Iterator<Item = (usize, &'a str)>,
    frames: usize,
    n_raw: usize,
    path: &Path,
    last_line: usize,
) -> Result<Vec<f64>, FormatError> {
    let mut values = Vec::new();
    let mut found = 0;
    for (line, l) in rest {
        if found == frames {
            return Err(FormatError::Syntax {
                path: path.to_path_buf(),
                line,
                expected: format!("end of file after the {frames} frames declared"),
                found: quoted(l),
            });
        }
        let cells: Vec<&str> = l.split_whitespace().collect();
        if cells.len() != n_raw {
            return Err(FormatError::ValueCount {
                path: path.to_path_buf(),
                line,
                what: "one per channel of the hierarchy".into(),
                expected: n_raw,
                found: cells.len(),
            });
        }
        for (j, c) in cells.iter().enumerate() {
            values.push(number(
                c,
                path,
                line,
                &format!("a number (value {})", j + 1),
            )?);
        }
        found += 1;
    }
    if found < frames {
        return Err(FormatError::Truncated {
            path: path.to_path_buf(),
            line: last_line,
            declared: frames,
            found,
        });
    }
    if found == 0 {
        return Err(FormatError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(values)
}

/// The joints from the `ROOT` keyword on `root_line` to the root's closing `}`, in hierarchy
/// order. The nesting is followed with a depth count, not recursion, so a hierarchy nested
/// deeper than [`MAX_DEPTH`] is an error rather than a stack overflow; more than
/// [`MAX_JOINTS`] joints or [`MAX_CHANNELS`] channels are errors too.
fn parse_joints(tk: &mut Tokens, root_line: usize) -> Result<Vec<Joint>, FormatError> {
    let mut joints = Vec::new();
    let mut n_channels = 0;
    joint_header(tk, root_line, true, &mut joints, &mut n_channels)?;
    // Joints open at this point of the hierarchy: the root and those nested in it.
    let mut depth = 1usize;
    while depth > 0 {
        let t = tk.next("\"JOINT\", \"End Site\" or \"}\"")?;
        match t.text.to_ascii_lowercase().as_str() {
            "}" => depth -= 1,
            "joint" => {
                if depth == MAX_DEPTH {
                    return Err(tk.too_many(t.line, "levels of nested joints", MAX_DEPTH));
                }
                if joints.len() == MAX_JOINTS {
                    return Err(tk.too_many(t.line, "joints", MAX_JOINTS));
                }
                joint_header(tk, t.line, false, &mut joints, &mut n_channels)?;
                depth += 1;
            }
            "end" => {
                // `End Site { OFFSET x y z }`: a leaf without channels.
                tk.rest_of_line(t.line);
                tk.expect("{")?;
                tk.expect("OFFSET")?;
                for _ in 0..3 {
                    tk.number("an OFFSET coordinate")?;
                }
                tk.expect("}")?;
            }
            _ => {
                return Err(tk.syntax(t.line, "\"JOINT\", \"End Site\" or \"}\"", quoted(t.text)));
            }
        }
    }
    Ok(joints)
}

/// A joint after its `ROOT`/`JOINT` keyword on `line`, up to its children: name, `{`,
/// `OFFSET`, `CHANNELS`, pushed onto `joints`; `n_channels` counts the channels so far.
fn joint_header(
    tk: &mut Tokens,
    line: usize,
    is_root: bool,
    joints: &mut Vec<Joint>,
    n_channels: &mut usize,
) -> Result<(), FormatError> {
    let name: Vec<&str> = tk.rest_of_line(line).iter().map(|t| t.text).collect();
    if name.is_empty() {
        return Err(tk.syntax(line, "a joint name", "end of line".into()));
    }
    let name = name.join(" ");
    tk.expect("{")?;
    tk.expect("OFFSET")?;
    for _ in 0..3 {
        tk.number("an OFFSET coordinate")?;
    }
    let mut joint = Joint {
        name,
        is_root,
        dofs: Vec::new(),
        composition: Composition::Intrinsic,
        axis: DQuat::IDENTITY,
    };
    if tk
        .peek()
        .is_some_and(|t| t.text.eq_ignore_ascii_case("CHANNELS"))
    {
        let kw = tk.next("\"CHANNELS\"")?;
        let rest = tk.rest_of_line(kw.line);
        let Some((count, names)) = rest.split_first() else {
            return Err(tk.syntax(kw.line, "a channel count", "end of line".into()));
        };
        let declared: usize = count
            .text
            .parse()
            .map_err(|_| tk.syntax(kw.line, "a channel count", quoted(count.text)))?;
        if names.len() != declared {
            return Err(FormatError::ChannelCount {
                path: tk.path.to_path_buf(),
                line: kw.line,
                declared,
                found: names.len(),
            });
        }
        *n_channels += declared;
        if *n_channels > MAX_CHANNELS {
            return Err(tk.too_many(kw.line, "channels", MAX_CHANNELS));
        }
        for n in names {
            let dof = channel(n.text).ok_or_else(|| {
                tk.syntax(
                    n.line,
                    "a channel name (Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation)",
                    quoted(n.text),
                )
            })?;
            joint.dofs.push(dof);
        }
    }
    joints.push(joint);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::features::{Features, extract, joint_rotation};
    use glam::DVec3;

    const TWO_JOINTS: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 5 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Knee
  {
    OFFSET 0 -5 0
    CHANNELS 1 Xrotation
    End Site
    {
      OFFSET 0 -5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 90 90 0 90 0 90 10
4 5 6 0 0 0 0 0 0 -20
";

    fn p() -> &'static Path {
        Path::new("t.bvh")
    }

    #[test]
    fn parses_hierarchy_channels_end_sites_and_rate() {
        let m = parse(TWO_JOINTS, p()).unwrap();
        let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["Hips", "Chest", "Knee"]);
        assert_eq!(
            m.joints[0].dofs,
            [
                Dof::Translation(Axis::X),
                Dof::Translation(Axis::Y),
                Dof::Translation(Axis::Z),
                Dof::Rotation(Axis::Z),
                Dof::Rotation(Axis::X),
                Dof::Rotation(Axis::Y)
            ]
        );
        assert_eq!(m.joints[2].dofs, [Dof::Rotation(Axis::X)]);
        assert!(m.joints[0].is_root && !m.joints[1].is_root);
        assert_eq!(m.n_frames(), 2);
        assert!((m.frame_rate_hz - 25.0).abs() < 1e-12);
        assert_eq!(m.values[9], 10.0);
        assert_eq!(m.values[19], -20.0);
    }

    #[test]
    fn known_rotations_follow_the_listed_order() {
        let m = parse(TWO_JOINTS, p()).unwrap();
        let d = std::f64::consts::PI / 180.0;
        // Hips: Zrotation 90, Xrotation 90, Yrotation 0 = Rz·Rx: x→y, y→z, z→x.
        let q = joint_rotation(&m.joints[0], &m.values[0..6], d);
        assert!(
            (q * DVec3::X - DVec3::Y).length() < 1e-12,
            "{:?}",
            q * DVec3::X
        );
        assert!((q * DVec3::Y - DVec3::Z).length() < 1e-12);
        // 120 degrees about (1,1,1)/sqrt 3.
        let e = q.to_scaled_axis();
        let k = 2.0 * std::f64::consts::PI / 3.0 / 3f64.sqrt();
        assert!((e - DVec3::splat(k)).length() < 1e-12, "{e:?}");
        // Chest: Xrotation 90, Yrotation 0, Zrotation 90 = Rx·Rz: x→z, y→-x, z→-y.
        let q = joint_rotation(&m.joints[1], &m.values[6..9], d);
        assert!((q * DVec3::X - DVec3::Z).length() < 1e-12);
        assert!((q * DVec3::Y + DVec3::X).length() < 1e-12);
        assert!((q * DVec3::Z + DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn features_name_channels_in_file_order() {
        let m = parse(TWO_JOINTS, p()).unwrap();
        let f = extract(&m, Features::Euler, true, &[], p()).unwrap();
        assert_eq!(
            f.channels.join(","),
            "Hips.tx,Hips.ty,Hips.tz,Hips.rz,Hips.rx,Hips.ry,Chest.rx,Chest.ry,Chest.rz,Knee.rx"
        );
        assert_eq!(&f.values[..10], &m.values[..10]);
        let f = extract(&m, Features::Expmap, false, &[], p()).unwrap();
        assert_eq!(
            f.channels.join(","),
            "Hips.ex,Hips.ey,Hips.ez,Chest.ex,Chest.ey,Chest.ez,Knee.ex,Knee.ey,Knee.ez"
        );
        // Knee: 10 degrees about x, then -20.
        assert!((f.values[6] - 10f64.to_radians()).abs() < 1e-12);
        assert!((f.values[9 + 6] + 20f64.to_radians()).abs() < 1e-12);
        let f = extract(&m, Features::Quat, true, &["Chest".into()], p()).unwrap();
        assert_eq!(f.channels.join(","), "Chest.qw,Chest.qx,Chest.qy,Chest.qz");
        assert_eq!(f.values.len(), 8);
        assert!((f.values[4] - 1.0).abs() < 1e-12);
    }

    fn err(text: &str) -> String {
        parse(text, p()).unwrap_err().to_string()
    }

    #[test]
    fn malformed_files_give_exact_errors() {
        assert_eq!(
            err(&TWO_JOINTS.replace("Frames: 2", "Frames: 3")),
            "t.bvh:29: motion block truncated: 3 frames declared, 2 found"
        );
        assert_eq!(
            err(&TWO_JOINTS.replace(
                "CHANNELS 3 Xrotation Yrotation Zrotation",
                "CHANNELS 3 Xrotation Yrotation"
            )),
            "t.bvh:9: CHANNELS declares 3 channels, 2 names follow"
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("4 5 6 0 0 0 0 0 0 -20", "4 5 6 0 0 0 0 0 0")),
            "t.bvh:29: expected 10 values (one per channel of the hierarchy), found 9"
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("4 5 6 0 0 0", "4 5 six 0 0 0")),
            "t.bvh:29: expected a number (value 3), found \"six\""
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("4 5 6 0 0 0", "4 5 NaN 0 0 0")),
            "t.bvh:29: expected a number (value 3), found \"NaN\""
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("Yrotation Zrotation", "Yrotation Wrotation")),
            "t.bvh:9: expected a channel name (Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation), found \"Wrotation\""
        );
        assert_eq!(
            err(&TWO_JOINTS.replace(
                "OFFSET 0 5 0\n    CHANNELS",
                "OFFSET 0 five 0\n    CHANNELS"
            )),
            "t.bvh:8: expected an OFFSET coordinate, found \"five\""
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("Frame Time: 0.04", "Frame Time: 0")),
            "t.bvh:27: expected a frame time in [0.00001, 1000] seconds, found 0"
        );
        assert_eq!(
            err(&TWO_JOINTS.replace("Frame Time: 0.04", "FrameTime 0.04")),
            "t.bvh:27: expected \"Frame Time: <seconds per frame>\", found \"FrameTime 0.04\""
        );
        // The hierarchy cut off inside a joint.
        let cut: String = TWO_JOINTS.lines().take(14).collect::<Vec<_>>().join("\n");
        assert_eq!(
            err(&cut),
            "t.bvh:14: expected \"JOINT\", \"End Site\" or \"}\", found end of file"
        );
        assert_eq!(
            err(&format!("{TWO_JOINTS}7 8 9 0 0 0 0 0 0 0\n")),
            "t.bvh:30: expected end of file after the 2 frames declared, found \"7 8 9 0 0 0 0 0 0 0\""
        );
        assert_eq!(
            err(&TWO_JOINTS
                .replace("Frames: 2", "Frames: 0")
                .replace("1 2 3 90 90 0 90 0 90 10\n4 5 6 0 0 0 0 0 0 -20\n", "")),
            "t.bvh: no frames"
        );
        assert_eq!(
            err("HIERARCHY\nJOINT x\n"),
            "t.bvh:2: expected \"ROOT\", found \"JOINT\""
        );
    }
}
