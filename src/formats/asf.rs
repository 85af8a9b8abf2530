//! CMU / Acclaim ASF skeletons: `:units` (the `angle` unit), `:root` (`order` of the root's
//! dofs, `axis` order and `orientation`), `:bonedata` blocks (`name`, `axis a b c ORDER`,
//! `dof rx ry rz`, ...); `:hierarchy` and the other sections are not needed for features and
//! are skipped.
//!
//! A bone's `axis` gives the orientation C of its local axes: the angles a, b, c about x, y, z,
//! applied in ORDER about fixed axes (`XYZ` is C = Rz(c)·Ry(b)·Rx(a)). AMC dof values rotate
//! about those local axes in the `dof` order given, the first listed first
//! ([`Composition::Extrinsic`]).

use std::f64::consts::PI;
use std::path::Path;

use glam::DQuat;

use super::features::{Axis, Composition, Dof};
use super::{FormatError, number, quoted, read_text};
use crate::frame::{MAX_CHANNELS, MAX_JOINTS};

/// A bone of the skeleton (the root is the bone named `root`).
#[derive(Debug, Clone, PartialEq)]
pub struct Bone {
    /// Its name.
    pub name: String,
    /// Its dofs in the order AMC lines give their values.
    pub dofs: Vec<Dof>,
    /// C, the orientation of its local axes.
    pub axis: DQuat,
}

/// An ASF skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    /// `root` first, then the bones in `:bonedata` order.
    pub bones: Vec<Bone>,
    /// Multiply an angle by this to get radians (`angle deg` or `rad` of `:units`).
    pub angle_to_rad: f64,
}

impl Skeleton {
    /// The bone named `name`.
    pub fn bone(&self, name: &str) -> Option<&Bone> {
        self.bones.iter().find(|b| b.name == name)
    }
}

/// How the bones compose their rotations.
pub const COMPOSITION: Composition = Composition::Extrinsic;

/// Reads an ASF file.
pub fn read(path: &Path) -> Result<Skeleton, FormatError> {
    parse(&read_text(path)?, path)
}

fn syntax(path: &Path, line: usize, expected: &str, found: String) -> FormatError {
    FormatError::Syntax {
        path: path.to_path_buf(),
        line,
        expected: expected.to_string(),
        found,
    }
}

/// Parses an axis order such as `XYZ` (a permutation of x, y, z, any case).
fn axis_order(token: &str, path: &Path, line: usize) -> Result<[Axis; 3], FormatError> {
    let axes: Vec<Axis> = token.chars().filter_map(Axis::from_letter).collect();
    let bad = || syntax(path, line, "an axis order such as XYZ", quoted(token));
    if token.len() != 3 || axes.len() != 3 {
        return Err(bad());
    }
    if axes[0] == axes[1] || axes[1] == axes[2] || axes[0] == axes[2] {
        return Err(bad());
    }
    Ok([axes[0], axes[1], axes[2]])
}

/// C from angles about x, y, z applied in `order` about fixed axes.
fn orientation(angles: [f64; 3], order: [Axis; 3], angle_to_rad: f64) -> DQuat {
    let angle = |a: Axis| match a {
        Axis::X => angles[0],
        Axis::Y => angles[1],
        Axis::Z => angles[2],
    };
    COMPOSITION.compose(order.map(|a| a.rotation(angle(a) * angle_to_rad)))
}

/// Parses one dof name (`rx`, `TY`, `l`, ...).
fn dof(token: &str, path: &Path, line: usize) -> Result<Dof, FormatError> {
    let lower = token.to_ascii_lowercase();
    let mut c = lower.chars();
    let d = match (c.next(), c.next(), c.next()) {
        (Some('l'), None, None) => Some(Dof::Length),
        (Some('r'), Some(a), None) => Axis::from_letter(a).map(Dof::Rotation),
        (Some('t'), Some(a), None) => Axis::from_letter(a).map(Dof::Translation),
        _ => None,
    };
    d.ok_or_else(|| {
        syntax(
            path,
            line,
            "a dof (rx, ry, rz, tx, ty, tz or l)",
            quoted(token),
        )
    })
}

fn numbers<const N: usize>(
    cells: &[&str],
    path: &Path,
    line: usize,
    what: &str,
) -> Result<[f64; N], FormatError> {
    let mut out = [0.0; N];
    for (i, o) in out.iter_mut().enumerate() {
        let cell = cells
            .get(i)
            .ok_or_else(|| syntax(path, line, what, "end of line".into()))?;
        *o = number(cell, path, line, what)?;
    }
    Ok(out)
}

/// A bone block being read.
struct Partial {
    line: usize,
    name: Option<String>,
    dofs: Vec<Dof>,
    axis: ([f64; 3], [Axis; 3]),
}

/// Parses ASF text (`path` names the source in errors).
pub fn parse(text: &str, path: &Path) -> Result<Skeleton, FormatError> {
    let mut p = AsfParser::new(path);
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        p.line(l, i + 1)?;
    }
    p.finish(text.lines().count())
}

/// The ASF parser's state between lines: the section, the units, the root's and the bones' data.
struct AsfParser<'a> {
    path: &'a Path,
    section: String,
    angle_to_rad: f64,
    root_dofs: Vec<Dof>,
    root_order: [Axis; 3],
    root_orientation: [f64; 3],
    raw_bones: Vec<Partial>,
    /// The dofs of `raw_bones`.
    n_dofs: usize,
    /// The bone between `begin` and `end`.
    current: Option<Partial>,
    seen_bonedata: bool,
}

impl<'a> AsfParser<'a> {
    fn new(path: &'a Path) -> Self {
        Self {
            path,
            section: String::new(),
            angle_to_rad: PI / 180.0,
            root_dofs: [
                Dof::Translation(Axis::X),
                Dof::Translation(Axis::Y),
                Dof::Translation(Axis::Z),
                Dof::Rotation(Axis::X),
                Dof::Rotation(Axis::Y),
                Dof::Rotation(Axis::Z),
            ]
            .into(),
            root_order: [Axis::X, Axis::Y, Axis::Z],
            root_orientation: [0.0; 3],
            raw_bones: Vec::new(),
            n_dofs: 0,
            current: None,
            seen_bonedata: false,
        }
    }

    /// One non-empty, non-comment line `l` (1-based number `line`).
    fn line(&mut self, l: &str, line: usize) -> Result<(), FormatError> {
        let path = self.path;
        let cells: Vec<&str> = l.split_whitespace().collect();
        if let Some(name) = cells[0].strip_prefix(':') {
            if let Some(b) = &self.current {
                return Err(
                    syntax(path, line, "\"end\" of the bone begun", quoted(l)).with_begin(b.line)
                );
            }
            self.section = name.to_ascii_lowercase();
            self.seen_bonedata |= self.section == "bonedata";
            // `:units` and friends may carry a value on the same line (`:version 1.10`).
            return Ok(());
        }
        let key = cells[0].to_ascii_lowercase();
        match self.section.as_str() {
            "units" if key == "angle" => {
                self.angle_to_rad = match cells.get(1).map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("deg") | Some("degree") | Some("degrees") => PI / 180.0,
                    Some("rad") | Some("radian") | Some("radians") => 1.0,
                    _ => {
                        return Err(syntax(
                            path,
                            line,
                            "an angle unit (deg or rad)",
                            cells.get(1).map_or("end of line".into(), |c| quoted(c)),
                        ));
                    }
                }
            }
            "root" => self.root_line(&key, &cells, line)?,
            "bonedata" => self.bone_line(&key, &cells, l, line)?,
            _ => {}
        }
        Ok(())
    }

    /// A line of `:root`.
    fn root_line(&mut self, key: &str, cells: &[&str], line: usize) -> Result<(), FormatError> {
        let path = self.path;
        match key {
            "order" => {
                if cells.len() - 1 > MAX_CHANNELS {
                    return Err(FormatError::too_many(path, line, "dofs", MAX_CHANNELS));
                }
                self.root_dofs = cells[1..]
                    .iter()
                    .map(|c| dof(c, path, line))
                    .collect::<Result<_, _>>()?;
            }
            "axis" => {
                let token = cells.get(1).copied().unwrap_or("");
                self.root_order = axis_order(token, path, line)?;
            }
            "orientation" => {
                self.root_orientation = numbers(&cells[1..], path, line, "an orientation angle")?;
            }
            _ => {}
        }
        Ok(())
    }

    /// A line of `:bonedata`: `begin`, `end` or a line of the bone between them.
    fn bone_line(
        &mut self,
        key: &str,
        cells: &[&str],
        l: &str,
        line: usize,
    ) -> Result<(), FormatError> {
        let path = self.path;
        match key {
            "begin" => {
                if let Some(b) = &self.current {
                    return Err(syntax(path, line, "\"end\" of the bone begun", quoted(l))
                        .with_begin(b.line));
                }
                self.current = Some(Partial {
                    line,
                    name: None,
                    dofs: Vec::new(),
                    axis: ([0.0; 3], [Axis::X, Axis::Y, Axis::Z]),
                });
            }
            "end" => {
                let b = self
                    .current
                    .take()
                    .ok_or_else(|| syntax(path, line, "\"begin\"", quoted(l)))?;
                if b.name.is_none() {
                    return Err(syntax(path, line, "a \"name\" line in the bone", quoted(l))
                        .with_begin(b.line));
                }
                // The root is a bone too.
                if self.raw_bones.len() + 1 == MAX_JOINTS {
                    return Err(FormatError::too_many(path, line, "bones", MAX_JOINTS));
                }
                self.n_dofs += b.dofs.len();
                if self.n_dofs > MAX_CHANNELS {
                    return Err(FormatError::too_many(path, line, "dofs", MAX_CHANNELS));
                }
                self.raw_bones.push(b);
            }
            _ => {
                let Some(b) = self.current.as_mut() else {
                    return Err(syntax(path, line, "\"begin\"", quoted(l)));
                };
                match key {
                    "name" => {
                        let name = cells.get(1).ok_or_else(|| {
                            syntax(path, line, "a bone name", "end of line".into())
                        })?;
                        b.name = Some(name.to_string());
                    }
                    "axis" => {
                        let angles = numbers(&cells[1..], path, line, "an axis angle")?;
                        let token = cells.get(4).copied().unwrap_or("");
                        b.axis = (angles, axis_order(token, path, line)?);
                    }
                    "dof" => {
                        b.dofs = cells[1..]
                            .iter()
                            .map(|c| dof(c, path, line))
                            .collect::<Result<_, _>>()?;
                    }
                    // id, direction, length, limits (and their continuation lines), ...
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// The skeleton, once the file's `last_line` lines are read.
    fn finish(self, last_line: usize) -> Result<Skeleton, FormatError> {
        let path = self.path;
        if let Some(b) = self.current {
            return Err(syntax(
                path,
                last_line,
                "\"end\" of the bone begun",
                "end of file".into(),
            )
            .with_begin(b.line));
        }
        if !self.seen_bonedata {
            return Err(syntax(
                path,
                last_line.max(1),
                "a \":bonedata\" section",
                "end of file".into(),
            ));
        }
        let angle_to_rad = self.angle_to_rad;
        let mut bones = vec![Bone {
            name: "root".into(),
            dofs: self.root_dofs,
            axis: orientation(self.root_orientation, self.root_order, angle_to_rad),
        }];
        for b in self.raw_bones {
            let name = b.name.expect("checked at the bone's end");
            if bones.iter().any(|o| o.name == name) {
                return Err(FormatError::Bone {
                    path: path.to_path_buf(),
                    line: b.line,
                    bone: name,
                    problem: "is defined twice".into(),
                });
            }
            bones.push(Bone {
                name,
                dofs: b.dofs,
                axis: orientation(b.axis.0, b.axis.1, angle_to_rad),
            });
        }
        Ok(Skeleton {
            bones,
            angle_to_rad,
        })
    }
}

impl FormatError {
    /// Adds "(bone begun on line N)" to what a syntax error expected.
    fn with_begin(self, begin: usize) -> Self {
        match self {
            FormatError::Syntax {
                path,
                line,
                expected,
                found,
            } => FormatError::Syntax {
                path,
                line,
                expected: format!("{expected} on line {begin}"),
                found,
            },
            other => other,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use glam::DVec3;

    pub(crate) const SMALL: &str = "# a small skeleton
:version 1.10
:name VICON
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
  hand written for tests
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name hip
     direction 0 -1 0
     length 2
     axis 90 0 90  XYZ
  end
  begin
     id 2
     name knee
     direction 0 -1 0
     length 7
     axis 90 0 90  ZYX
    dof rx
    limits (-160.0 20.0)
  end
  begin
     id 3
     name ankle
     direction 0 0 1
     length 2
     axis 0 0 0  XYZ
    dof rz rx
    limits (-45.0 90.0)
           (-70.0 20.0)
  end
:hierarchy
  begin
    root hip
    hip knee
    knee ankle
  end
";

    #[test]
    fn parses_bones_dofs_and_axes() {
        let s = parse(SMALL, Path::new("s.asf")).unwrap();
        let names: Vec<&str> = s.bones.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["root", "hip", "knee", "ankle"]);
        assert_eq!(s.bones[0].dofs.len(), 6);
        assert!(s.bones[1].dofs.is_empty());
        assert_eq!(
            s.bones[3].dofs,
            [Dof::Rotation(Axis::Z), Dof::Rotation(Axis::X)]
        );
        // hip: axis 90 0 90 XYZ = Rz(90)·Rx(90): x→y, y→z, z→x.
        let c = s.bones[1].axis;
        assert!((c * DVec3::X - DVec3::Y).length() < 1e-12);
        assert!((c * DVec3::Y - DVec3::Z).length() < 1e-12);
        // knee: the same angles in order ZYX = Rx(90)·Rz(90): x→z.
        let c = s.bones[2].axis;
        assert!((c * DVec3::X - DVec3::Z).length() < 1e-12);
    }

    fn err(text: &str) -> String {
        parse(text, Path::new("s.asf")).unwrap_err().to_string()
    }

    #[test]
    fn malformed_skeletons_give_exact_errors() {
        assert_eq!(
            err(&SMALL.replace("dof rz rx", "dof rz rq")),
            "s.asf:38: expected a dof (rx, ry, rz, tx, ty, tz or l), found \"rq\""
        );
        assert_eq!(
            err(&SMALL.replace("axis 90 0 90  ZYX", "axis 90 zero 90  ZYX")),
            "s.asf:28: expected an axis angle, found \"zero\""
        );
        assert_eq!(
            err(&SMALL.replace("axis 90 0 90  ZYX", "axis 90 0 90  ZZX")),
            "s.asf:28: expected an axis order such as XYZ, found \"ZZX\""
        );
        assert_eq!(
            err(&SMALL.replace("angle deg", "angle grad")),
            "s.asf:7: expected an angle unit (deg or rad), found \"grad\""
        );
        let cut: String = SMALL.lines().take(30).collect::<Vec<_>>().join("\n");
        assert_eq!(
            err(&cut),
            "s.asf:30: expected \"end\" of the bone begun on line 23, found end of file"
        );
        assert_eq!(
            err(&SMALL.replace("name ankle", "name knee")),
            "s.asf:32: bone \"knee\" is defined twice"
        );
    }
}
