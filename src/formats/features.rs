//! From a file's joints and raw values to the feature channels the model sees.
//!
//! Euler-angle channels wrap at ±180° and jump, which splits states that are one motion. So
//! besides `euler` (the file's values as written) each joint's rotation can be given as
//!
//! - `quat`: the unit quaternion (w, x, y, z), sign-flipped frame by frame so that consecutive
//!   quaternions lie in the same hemisphere (q and -q are the same rotation; the first frame
//!   has w >= 0);
//! - `expmap`: the exponential map (rotation axis times angle, radians), unwrapped over time:
//!   of the equivalent vectors u·(θ + 2πk), each frame takes the one nearest the previous
//!   frame's, so the track stays continuous where the angle passes π.
//!
//! The rotation of a joint composes its rotation degrees of freedom in the file format's
//! convention ([`Composition`]) and is expressed in the joint's rest axes: with C the joint's
//! axis orientation (ASF `axis`; identity for BVH) and M the composed dof rotation, the
//! feature rotation is C·M·C⁻¹.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::path::Path;

use super::FormatError;

/// How rotations become features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Features {
    /// The file's Euler angles as written (degrees, or the file's unit): `<joint>.rx|ry|rz`.
    Euler,
    /// Hemisphere-continuous unit quaternions: `<joint>.qw|qx|qy|qz`.
    Quat,
    /// Unwrapped exponential maps (axis · angle, radians): `<joint>.ex|ey|ez`.
    #[default]
    Expmap,
}

/// A coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    fn letter(self) -> char {
        match self {
            Axis::X => 'x',
            Axis::Y => 'y',
            Axis::Z => 'z',
        }
    }

    /// The rotation by `angle` radians about this axis.
    pub fn rotation(self, angle: f64) -> DQuat {
        match self {
            Axis::X => DQuat::from_rotation_x(angle),
            Axis::Y => DQuat::from_rotation_y(angle),
            Axis::Z => DQuat::from_rotation_z(angle),
        }
    }

    /// Parses `x`, `y` or `z` (any case).
    pub fn from_letter(c: char) -> Option<Self> {
        match c.to_ascii_lowercase() {
            'x' => Some(Axis::X),
            'y' => Some(Axis::Y),
            'z' => Some(Axis::Z),
            _ => None,
        }
    }
}

/// One degree of freedom of a joint, as the file stores it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dof {
    /// A translation along an axis (BVH `Xposition`, ASF `tx`): channel `<joint>.tx`.
    Translation(Axis),
    /// A rotation about an axis (BVH `Xrotation`, ASF `rx`): channel `<joint>.rx`.
    Rotation(Axis),
    /// A bone-length change (ASF `l`): channel `<joint>.l`.
    Length,
}

impl Dof {
    fn suffix(self) -> String {
        match self {
            Dof::Translation(a) => format!("t{}", a.letter()),
            Dof::Rotation(a) => format!("r{}", a.letter()),
            Dof::Length => "l".into(),
        }
    }
}

/// How a joint's rotation dofs, in the order the file lists them, compose to one rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Composition {
    /// BVH: each rotation turns about the axes already turned by the ones listed before it
    /// (intrinsic): `Zrotation Xrotation Yrotation` is M = Rz·Rx·Ry.
    Intrinsic,
    /// ASF/AMC: each rotation turns about the fixed local axes, the first listed first
    /// (extrinsic): `dof rx ry rz` is M = Rz·Ry·Rx.
    Extrinsic,
}

impl Composition {
    /// Composes rotations given in the file's listed order.
    pub fn compose(self, listed: impl IntoIterator<Item = DQuat>) -> DQuat {
        listed.into_iter().fold(DQuat::IDENTITY, |m, r| match self {
            Composition::Intrinsic => m * r,
            Composition::Extrinsic => r * m,
        })
    }
}

/// A joint (BVH) or bone (ASF) with the dofs the file gives values for.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Its name in the file.
    pub name: String,
    /// The skeleton's root (its translations are subject to `root_translation`).
    pub is_root: bool,
    /// The dofs in file order; their values are consecutive columns of [`Motion::values`].
    pub dofs: Vec<Dof>,
    /// How the rotation dofs compose.
    pub composition: Composition,
    /// C, the orientation of the joint's local axes (ASF `axis`; identity for BVH).
    pub axis: DQuat,
}

/// A file's skeleton and raw per-frame values.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The joints in the order their values appear in a frame.
    pub joints: Vec<Joint>,
    /// T x (all dofs) raw values, row-major, in the file's units.
    pub values: Vec<f64>,
    /// Multiply a rotation value by this to get radians (π/180 for degrees).
    pub angle_to_rad: f64,
    /// The frame rate the file states (or the format's default).
    pub frame_rate_hz: f64,
}

impl Motion {
    /// Values per frame.
    pub fn n_raw(&self) -> usize {
        self.joints.iter().map(|j| j.dofs.len()).sum()
    }

    /// T, the number of frames.
    pub fn n_frames(&self) -> usize {
        self.values.len().checked_div(self.n_raw()).unwrap_or(0)
    }
}

/// Where an output channel's values come from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// A raw column.
    Raw(usize),
    /// Component `k` of the rotation track of joint `j`.
    Rotation { joint: usize, k: usize },
}

/// The feature channels: names and T x D values.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMatrix {
    /// One name per channel.
    pub channels: Vec<String>,
    /// T x D values, row-major.
    pub values: Vec<f64>,
}

/// Turns a motion into feature channels.
///
/// `joints` selects: an entry naming a joint keeps all its channels, an entry naming a channel
/// (`lowerback.rx`) keeps that one; an empty list keeps everything. Channels keep the file's
/// order (joints as they appear in a frame; within a joint, translations and lengths in dof
/// order, then the rotation). `path` names the file in errors.
pub fn extract(
    motion: &Motion,
    features: Features,
    root_translation: bool,
    joints: &[String],
    path: &Path,
) -> Result<FeatureMatrix, FormatError> {
    let mut names = Vec::new();
    let mut sources = Vec::new();
    let mut column = 0;
    for (j, joint) in motion.joints.iter().enumerate() {
        let has_rotation = joint.dofs.iter().any(|d| matches!(d, Dof::Rotation(_)));
        for dof in &joint.dofs {
            let keep = match dof {
                Dof::Translation(_) => root_translation || !joint.is_root,
                Dof::Rotation(_) => features == Features::Euler,
                Dof::Length => true,
            };
            if keep {
                names.push(format!("{}.{}", joint.name, dof.suffix()));
                sources.push(Source::Raw(column));
            }
            column += 1;
        }
        if has_rotation {
            let suffixes: &[&str] = match features {
                Features::Euler => &[],
                Features::Quat => &["qw", "qx", "qy", "qz"],
                Features::Expmap => &["ex", "ey", "ez"],
            };
            for (k, s) in suffixes.iter().enumerate() {
                names.push(format!("{}.{s}", joint.name));
                sources.push(Source::Rotation { joint: j, k });
            }
        }
    }
    let joint_names: Vec<&str> = motion.joints.iter().map(|j| j.name.as_str()).collect();
    let keep = select(&names, &joint_names, joints, path)?;
    if keep.is_empty() {
        return Err(FormatError::NoChannels {
            path: path.to_path_buf(),
        });
    }
    let names: Vec<String> = keep.iter().map(|&i| names[i].clone()).collect();
    let sources: Vec<Source> = keep.iter().map(|&i| sources[i]).collect();

    // Rotation tracks of the joints that need one: T x 4 (quat) or T x 3 (expmap).
    let n_raw = motion.n_raw();
    let n_frames = motion.n_frames();
    let mut tracks: Vec<Option<Vec<f64>>> = vec![None; motion.joints.len()];
    let mut offset = 0;
    for (j, joint) in motion.joints.iter().enumerate() {
        let needed = sources
            .iter()
            .any(|s| matches!(s, Source::Rotation { joint, .. } if *joint == j));
        if needed {
            let quats = (0..n_frames).map(|t| {
                let raw = &motion.values[t * n_raw + offset..t * n_raw + offset + joint.dofs.len()];
                joint_rotation(joint, raw, motion.angle_to_rad)
            });
            tracks[j] = Some(match features {
                Features::Quat => quat_track(quats),
                _ => expmap_track(quats),
            });
        }
        offset += joint.dofs.len();
    }

    let width = match features {
        Features::Quat => 4,
        _ => 3,
    };
    let mut values = Vec::with_capacity(n_frames * sources.len());
    for t in 0..n_frames {
        for s in &sources {
            values.push(match *s {
                Source::Raw(c) => motion.values[t * n_raw + c],
                Source::Rotation { joint, k } => {
                    tracks[joint].as_ref().expect("track computed above")[t * width + k]
                }
            });
        }
    }
    Ok(FeatureMatrix {
        channels: names,
        values,
    })
}

/// The rotation of `joint` for one frame's raw values (its dofs, in file order): C·M·C⁻¹.
pub fn joint_rotation(joint: &Joint, raw: &[f64], angle_to_rad: f64) -> DQuat {
    let listed = joint.dofs.iter().zip(raw).filter_map(|(d, v)| match d {
        Dof::Rotation(a) => Some(a.rotation(v * angle_to_rad)),
        _ => None,
    });
    let m = joint.composition.compose(listed);
    (joint.axis * m * joint.axis.inverse()).normalize()
}

/// Quaternions (w, x, y, z) per frame, each flipped into the hemisphere of the previous one;
/// the first has w >= 0.
pub fn quat_track(quats: impl IntoIterator<Item = DQuat>) -> Vec<f64> {
    let mut out = Vec::new();
    let mut prev: Option<DQuat> = None;
    for q in quats {
        let q = match prev {
            Some(p) if p.dot(q) < 0.0 => -q,
            None if q.w < 0.0 => -q,
            _ => q,
        };
        out.extend_from_slice(&[q.w, q.x, q.y, q.z]);
        prev = Some(q);
    }
    out
}

/// Exponential maps (x, y, z) per frame, unwrapped: each frame's vector is the one of
/// u·(θ + 2πk), k an integer, nearest the previous frame's (the first has θ in [0, π]).
pub fn expmap_track(quats: impl IntoIterator<Item = DQuat>) -> Vec<f64> {
    let mut out = Vec::new();
    let mut prev: Option<DVec3> = None;
    for q in quats {
        let q = if q.w < 0.0 { -q } else { q };
        let v = DVec3::new(q.x, q.y, q.z);
        let s = v.length();
        // θ in [0, π]; u the unit axis (any unit vector for the identity).
        let theta = 2.0 * s.atan2(q.w);
        let e = match prev {
            None => {
                if s > 0.0 {
                    v / s * theta
                } else {
                    DVec3::ZERO
                }
            }
            Some(p) => {
                let u = if s > 1e-12 {
                    v / s
                } else if p.length() > 0.0 {
                    // The identity: any axis; the previous one keeps the track smooth.
                    p.normalize()
                } else {
                    DVec3::X
                };
                let k = ((u.dot(p) - theta) / TAU).round();
                u * (theta + TAU * k)
            }
        };
        debug_assert!(prev.is_some() || e.length() <= PI + 1e-9);
        out.extend_from_slice(&[e.x, e.y, e.z]);
        prev = Some(e);
    }
    out
}

/// Indices of the channels a selection keeps, in channel order. A channel `a.b` belongs to
/// joint `a` (the text before its last dot); `joints` lists the joint names known to exist
/// (they are named in the error when an entry matches nothing).
pub fn select(
    channels: &[String],
    joints: &[&str],
    selection: &[String],
    path: &Path,
) -> Result<Vec<usize>, FormatError> {
    if selection.is_empty() {
        return Ok((0..channels.len()).collect());
    }
    let joint_of = |c: &str| c.rsplit_once('.').map_or(c, |(j, _)| j).to_string();
    let mut keep = vec![false; channels.len()];
    for name in selection {
        let mut found = joints.contains(&name.as_str());
        for (i, c) in channels.iter().enumerate() {
            if c == name || joint_of(c) == *name {
                keep[i] = true;
                found = true;
            }
        }
        if !found {
            return Err(FormatError::Selection {
                path: path.to_path_buf(),
                name: name.clone(),
                available: joints.join(", "),
            });
        }
    }
    Ok((0..channels.len()).filter(|&i| keep[i]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_step(track: &[f64], width: usize) -> f64 {
        track
            .chunks(width)
            .zip(track.chunks(width).skip(1))
            .map(|(a, b)| {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (x - y) * (x - y))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn composition_order_is_the_formats_convention() {
        // BVH Zrotation 90, Xrotation 90 (intrinsic): Rz·Rx maps x→y, y→z, z→x.
        let r = Composition::Intrinsic
            .compose([Axis::Z.rotation(PI / 2.0), Axis::X.rotation(PI / 2.0)]);
        assert!((r * DVec3::X - DVec3::Y).length() < 1e-12);
        assert!((r * DVec3::Y - DVec3::Z).length() < 1e-12);
        // ASF dof rx ry ... with rx 90, rz 90 listed rx first (extrinsic): Rz·Rx as well.
        let r = Composition::Extrinsic
            .compose([Axis::X.rotation(PI / 2.0), Axis::Z.rotation(PI / 2.0)]);
        assert!((r * DVec3::X - DVec3::Y).length() < 1e-12);
        assert!((r * DVec3::Z - DVec3::X).length() < 1e-12);
    }

    #[test]
    fn expmap_unwraps_through_pi_and_beyond_two_pi() {
        // Steady rotation about y from 0 to 3 turns in 5 degree steps, the angle written
        // wrapped into (-180, 180] as Euler channels are.
        let wrapped = |deg: f64| deg - 360.0 * ((deg + 180.0) / 360.0).ceil() + 360.0;
        assert_eq!(wrapped(180.0), 180.0);
        assert_eq!(wrapped(185.0), -175.0);
        let quats: Vec<DQuat> = (0..=216)
            .map(|i| DQuat::from_rotation_y(wrapped(i as f64 * 5.0).to_radians()))
            .collect();
        let e = expmap_track(quats.iter().copied());
        assert!(max_step(&e, 3) < 5.0f64.to_radians() + 1e-9);
        // The angle keeps growing: 3 turns at the end.
        assert!(
            (e[216 * 3 + 1] - 3.0 * TAU).abs() < 1e-9,
            "{}",
            e[216 * 3 + 1]
        );
        let q = quat_track(quats.iter().copied());
        assert!(max_step(&q, 4) < 0.05);
        // Without the hemisphere flip the quaternion jumps where the wrapped angle does.
        let raw: Vec<f64> = quats.iter().flat_map(|q| [q.w, q.x, q.y, q.z]).collect();
        assert!(max_step(&raw, 4) > 1.9);
    }

    #[test]
    fn expmap_through_identity_keeps_the_axis() {
        // From +10 degrees about z back through 0 to -10: continuous, sign change on z.
        let quats = (-2..=2)
            .rev()
            .map(|i| DQuat::from_rotation_z((i as f64 * 5.0).to_radians()));
        let e = expmap_track(quats);
        assert!(max_step(&e, 3) < 5.0f64.to_radians() + 1e-9);
        assert!((e[14] + 10.0f64.to_radians()).abs() < 1e-12);
    }

    /// Rotations of a random walk, each given as q or -q at random.
    fn walk(steps: &[(f64, f64, f64, f64, bool)]) -> Vec<DQuat> {
        let mut q = DQuat::IDENTITY;
        steps
            .iter()
            .map(|&(x, y, z, angle, flip)| {
                let axis = DVec3::new(x, y, z);
                let axis = if axis.length() > 1e-3 {
                    axis.normalize()
                } else {
                    DVec3::X
                };
                q = (q * DQuat::from_axis_angle(axis, angle)).normalize();
                if flip { -q } else { q }
            })
            .collect()
    }

    proptest::proptest! {
        #[test]
        fn tracks_represent_each_rotation_and_take_the_nearest_representative(
            steps in proptest::collection::vec(
                (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -0.3..0.3f64, proptest::bool::ANY),
                1..200,
            )
        ) {
            let quats = walk(&steps);
            let e = expmap_track(quats.iter().copied());
            let q = quat_track(quats.iter().copied());
            for (t, want) in quats.iter().enumerate() {
                let got = DQuat::from_scaled_axis(DVec3::from_slice(&e[3 * t..3 * t + 3]));
                proptest::prop_assert!(got.dot(*want).abs() > 1.0 - 1e-9);
                let got = DQuat::from_xyzw(q[4 * t + 1], q[4 * t + 2], q[4 * t + 3], q[4 * t]);
                proptest::prop_assert!(got.dot(*want).abs() > 1.0 - 1e-12);
                if t > 0 {
                    let prev = DQuat::from_xyzw(q[4 * t - 3], q[4 * t - 2], q[4 * t - 1], q[4 * t - 4]);
                    proptest::prop_assert!(got.dot(prev) >= 0.0);
                    // No representative u·(θ + 2πk) is nearer the previous vector.
                    let p = DVec3::from_slice(&e[3 * t - 3..3 * t]);
                    let chosen = (DVec3::from_slice(&e[3 * t..3 * t + 3]) - p).length();
                    let c = if want.w < 0.0 { -*want } else { *want };
                    let (u, theta) = c.to_axis_angle();
                    for k in -3..=3 {
                        let other = u * (theta + TAU * k as f64);
                        proptest::prop_assert!(chosen <= (other - p).length() + 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn selection_keeps_file_order_and_names_unknowns() {
        let ch: Vec<String> = ["a.tx", "a.rx", "b.rx", "b.rz", "c.ex"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let sel = |s: &[&str]| {
            let s: Vec<String> = s.iter().map(|x| x.to_string()).collect();
            select(&ch, &["a", "b", "c"], &s, Path::new("f.bvh"))
        };
        assert_eq!(sel(&["c", "a.rx", "b.rz"]).unwrap(), vec![1, 3, 4]);
        assert_eq!(sel(&[]).unwrap(), vec![0, 1, 2, 3, 4]);
        let e = sel(&["d"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.bvh: no joint or channel named \"d\" (joints: a, b, c)"
        );
    }
}
