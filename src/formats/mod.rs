//! Motion-capture files: BVH ([`bvh`]) and CMU ASF/AMC ([`asf`], [`amc`]), turned into the
//! feature matrix the model sees ([`features`]).
//!
//! Each reader parses its file into a [`Motion`]: the joints with their degrees of freedom as
//! the file stores them, and the raw values. [`features::extract`] turns a [`Motion`] into
//! channels: the file's Euler angles as written (`euler`), hemisphere-continuous unit
//! quaternions (`quat`) or unwrapped exponential maps (`expmap`, the default). Errors name the
//! file, the line and what was expected there.
//!
//! Most callers go through [`Recording::read`] / [`Recording::read_with`] ([`read`]), which pick
//! the reader by extension.

pub mod amc;
pub mod asf;
pub mod bvh;
pub mod features;
pub mod read;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use features::{Features, Motion};
pub use read::{FrameError, ReadOptions, parse_csv, read_all, read_all_with, read_csv};

use crate::frame::Recording;

/// Errors reading motion-capture files.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A token is not what the grammar expects here.
    #[error("{path}:{line}: expected {expected}, found {found}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What the grammar expects.
        expected: String,
        /// What is there (quoted), or `end of file`.
        found: String,
    },
    /// A BVH `CHANNELS n` line names another number of channels than n.
    #[error("{path}:{line}: CHANNELS declares {declared} channels, {found} names follow")]
    ChannelCount {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The declared count.
        declared: usize,
        /// Names on the line.
        found: usize,
    },
    /// A frame (BVH) or bone line (AMC) holds the wrong number of values.
    #[error("{path}:{line}: expected {expected} values ({what}), found {found}")]
    ValueCount {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What the values are for.
        what: String,
        /// The count the skeleton implies.
        expected: usize,
        /// The count on the line.
        found: usize,
    },
    /// The motion block ends before the declared number of frames.
    #[error("{path}:{line}: motion block truncated: {declared} frames declared, {found} found")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The last line of the file.
        line: usize,
        /// Frames declared in the header.
        declared: usize,
        /// Complete frames read.
        found: usize,
    },
    /// An AMC frame lacks a bone that earlier frames have.
    #[error("{path}:{line}: frame {frame} lacks bone {bone} (every frame must give every bone)")]
    MissingBone {
        /// The file.
        path: PathBuf,
        /// The line where the frame ends.
        line: usize,
        /// The frame number as written.
        frame: i64,
        /// The missing bone.
        bone: String,
    },
    /// An AMC line names a bone its ASF skeleton does not have (or gives it twice).
    #[error("{path}:{line}: bone {bone:?} {problem}")]
    Bone {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The bone.
        bone: String,
        /// What is wrong with it.
        problem: String,
    },
    /// No ASF skeleton was given or found beside an AMC file.
    #[error("{amc}: no ASF skeleton found (looked for {tried}); give one with --asf FILE")]
    NoSkeleton {
        /// The AMC file.
        amc: PathBuf,
        /// The candidates looked for, comma-separated.
        tried: String,
    },
    /// The file declares more of something than the readers accept ([`crate::frame::MAX_JOINTS`],
    /// [`crate::frame::MAX_DEPTH`], [`crate::frame::MAX_CHANNELS`]).
    #[error("{path}:{line}: more than {limit} {what}")]
    TooMany {
        /// The file.
        path: PathBuf,
        /// 1-based line where the limit is passed.
        line: usize,
        /// What there are too many of (`joints`, `levels of nested joints`, `channels`).
        what: &'static str,
        /// The limit.
        limit: usize,
    },
    /// The file holds no frame.
    #[error("{path}: no frames")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A joint selection names nothing in the file.
    #[error("{path}: no joint or channel named {name:?} (joints: {available})")]
    Selection {
        /// The file.
        path: PathBuf,
        /// The name that matched nothing.
        name: String,
        /// The file's joints, comma-separated.
        available: String,
    },
    /// The options leave no channel.
    #[error("{path}: no channels left (the joints selected have no degrees of freedom)")]
    NoChannels {
        /// The file.
        path: PathBuf,
    },
    /// A joint selection on a CSV file without a header row.
    #[error("{path}: a joint selection needs a CSV header row naming the channels")]
    NoHeader {
        /// The file.
        path: PathBuf,
    },
}

/// Reads a whole file as text, naming it in the error.
pub(crate) fn read_text(path: &Path) -> Result<String, FormatError> {
    std::fs::read_to_string(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl FormatError {
    /// [`FormatError::TooMany`]: `path` passes the readers' `limit` of `what` on `line`.
    pub(crate) fn too_many(path: &Path, line: usize, what: &'static str, limit: usize) -> Self {
        FormatError::TooMany {
            path: path.to_path_buf(),
            line,
            what,
            limit,
        }
    }
}

/// Quotes a token for an error message.
pub(crate) fn quoted(token: &str) -> String {
    format!("{token:?}")
}

/// A number as an error shows it: in exponent form when very large or small, so a `1e300`
/// stays short.
pub(crate) fn shown(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e16).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// Parses a finite number, or a [`FormatError::Syntax`] naming `what` was expected.
pub(crate) fn number(
    token: &str,
    path: &Path,
    line: usize,
    what: &str,
) -> Result<f64, FormatError> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(FormatError::Syntax {
            path: path.to_path_buf(),
            line,
            expected: what.to_string(),
            found: quoted(token),
        }),
    }
}

/// Writes a recording as CSV: a header row naming the channels (`c1..cD` when it has no
/// names), then one row per frame. Numbers are written so that reading them back gives the
/// same `f64`s.
pub fn write_csv(recording: &Recording, out: &mut impl Write) -> std::io::Result<()> {
    match &recording.channels {
        Some(names) => writeln!(out, "{}", names.join(","))?,
        None => {
            let names: Vec<String> = (1..=recording.n_dims).map(|j| format!("c{j}")).collect();
            writeln!(out, "{}", names.join(","))?;
        }
    }
    let mut row = String::new();
    for t in 0..recording.n_frames() {
        row.clear();
        for (j, v) in recording.frame(t).iter().enumerate() {
            if j > 0 {
                row.push(',');
            }
            // Display of f64 is the shortest text that parses back to the same value.
            // Negative zero is written as 0 so that the output reads cleanly.
            let v = if *v == 0.0 { 0.0 } else { *v };
            row.push_str(&v.to_string());
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_csv_round_trips_values_exactly() {
        let rec = Recording {
            name: "x".into(),
            path: "x.bvh".into(),
            n_dims: 2,
            values: vec![0.1, -1e-7, 1.0 / 3.0, -0.0],
            channels: Some(vec!["a.rx".into(), "a.ry".into()]),
            frame_rate_hz: Some(30.0),
        };
        let mut out = Vec::new();
        write_csv(&rec, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.starts_with("a.rx,a.ry\n"), "{text}");
        let back = crate::formats::parse_csv(&text, Path::new("y.csv")).unwrap();
        assert_eq!(back.channels, rec.channels);
        assert_eq!(&back.values[..3], &rec.values[..3]);
        assert_eq!(back.values[3], 0.0);
    }
}
