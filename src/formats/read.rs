//! Recordings from files: CSV (one frame per row, comma-separated numbers, an optional header
//! row naming the channels) read here, BVH and CMU AMC by their readers, as the features
//! [`ReadOptions`] choose. Errors name the file, line and column.

use std::path::{Path, PathBuf};

use super::{Features, FormatError};
use crate::frame::{MAX_CHANNELS, Recording};

/// Errors reading frames.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file holds no frame.
    #[error("{path}: no frames (the file is empty or holds only a header)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A cell is not a number.
    #[error("{path}:{line}: column {column}: not a number: {cell:?}")]
    NonNumeric {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The cell's text.
        cell: String,
    },
    /// A cell is NaN or infinite.
    #[error("{path}:{line}: column {column}: value is not finite ({cell})")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The cell's text.
        cell: String,
    },
    /// A row has another number of cells than the first.
    #[error("{path}:{line}: expected {expected} values (as on line {first_line}), found {found}")]
    Ragged {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The first data line.
        first_line: usize,
        /// Width of the first data row.
        expected: usize,
        /// Width of this row.
        found: usize,
    },
    /// Files given together have different widths.
    #[error(
        "{path}: {found} values per frame, but {first} has {expected}; files sharing one model must agree"
    )]
    WidthMismatch {
        /// The file that disagrees.
        path: PathBuf,
        /// The first file.
        first: PathBuf,
        /// Width of the first file.
        expected: usize,
        /// Width of this file.
        found: usize,
    },
    /// The file's format is not known.
    #[error("{path}: unknown input format (expected .csv, .bvh or .amc)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A BVH or ASF/AMC file (or a joint selection) is malformed.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The file has more channels than [`crate::frame::MAX_CHANNELS`].
    #[error("{path}: {found} channels, more than the {limit} a recording may have")]
    TooWide {
        /// The file.
        path: PathBuf,
        /// Its channels (CSV: the first row's cells; BVH/AMC: the features).
        found: usize,
        /// [`crate::frame::MAX_CHANNELS`].
        limit: usize,
    },
    /// A frame rate (an override, or the file's) out of [`crate::frame::MIN_RATE_HZ`,
    /// `MAX_RATE_HZ`].
    #[error("frame rate {rate_hz} Hz: must be in [0.001, 100000]")]
    Rate {
        /// The rate given.
        rate_hz: f64,
    },
}

/// How files are read: which channels, as which features, at which rate.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    /// The ASF skeleton of AMC files (default: found beside the AMC, see
    /// [`super::amc::find_skeleton`]).
    pub asf: Option<PathBuf>,
    /// Keep only these joints (all their channels) or channels (`joint.rx`); empty = all.
    /// For CSV, the header's names (a column `a.b` belongs to joint `a`).
    pub joints: Vec<String>,
    /// Rotation features of BVH/AMC joints.
    pub features: Features,
    /// Keep the root's translation channels.
    pub root_translation: bool,
    /// Overrides the file's frame rate (BVH `Frame Time`, AMC's 120 Hz; CSV states none).
    pub rate_hz: Option<f64>,
}

impl Default for ReadOptions {
    /// Every channel, exponential maps, the root's translation, the file's rate (the `[input]`
    /// defaults; `InputConfig::read_options` makes the options of a config).
    fn default() -> Self {
        Self {
            asf: None,
            joints: Vec::new(),
            features: Features::Expmap,
            root_translation: true,
            rate_hz: None,
        }
    }
}

impl Recording {
    /// Reads a file by its extension (`.csv`/`.txt`/none, `.bvh`, `.amc`) with the default
    /// [`ReadOptions`].
    pub fn read(path: &Path) -> Result<Self, FrameError> {
        Self::read_with(path, &ReadOptions::default())
    }

    /// Reads a file by its extension with `options`.
    pub fn read_with(path: &Path, options: &ReadOptions) -> Result<Self, FrameError> {
        if let Some(rate_hz) = options.rate_hz
            && !crate::frame::rate_in_range(rate_hz)
        {
            return Err(FrameError::Rate { rate_hz });
        }
        let motion = match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("csv") | Some("txt") | None => {
                let mut r = read_csv(path)?;
                r.select(&options.joints)?;
                r.frame_rate_hz = options.rate_hz;
                return Ok(r);
            }
            Some("bvh") => super::bvh::read(path)?,
            Some("amc") => super::amc::read(path, options.asf.as_deref())?,
            _ => {
                return Err(FrameError::UnknownFormat {
                    path: path.to_path_buf(),
                });
            }
        };
        let f = super::features::extract(
            &motion,
            options.features,
            options.root_translation,
            &options.joints,
            path,
        )?;
        // The features of 1024 channels can be wider (a quaternion per rotation triple).
        if f.channels.len() > MAX_CHANNELS {
            return Err(FrameError::TooWide {
                path: path.to_path_buf(),
                found: f.channels.len(),
                limit: MAX_CHANNELS,
            });
        }
        Ok(Recording {
            name: stem(path),
            path: path.to_path_buf(),
            n_dims: f.channels.len(),
            values: f.values,
            channels: Some(f.channels),
            frame_rate_hz: Some(options.rate_hz.unwrap_or(motion.frame_rate_hz)),
        })
    }

    /// Keeps the channels a joint selection names (see [`ReadOptions::joints`]); the
    /// recording must name its channels.
    fn select(&mut self, joints: &[String]) -> Result<(), FormatError> {
        if joints.is_empty() {
            return Ok(());
        }
        let Some(channels) = &self.channels else {
            return Err(FormatError::NoHeader {
                path: self.path.clone(),
            });
        };
        let mut names: Vec<&str> = Vec::new();
        for c in channels {
            let j = c.rsplit_once('.').map_or(c.as_str(), |(j, _)| j);
            if !names.contains(&j) {
                names.push(j);
            }
        }
        let keep = super::features::select(channels, &names, joints, &self.path)?;
        let n_frames = self.n_frames();
        let values = (0..n_frames)
            .flat_map(|t| keep.iter().map(move |&j| (t, j)))
            .map(|(t, j)| self.values[t * self.n_dims + j])
            .collect();
        self.channels = Some(keep.iter().map(|&j| channels[j].clone()).collect());
        self.values = values;
        self.n_dims = keep.len();
        Ok(())
    }
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording")
        .to_string()
}

/// Reads several files that share one model: all must have the same width.
pub fn read_all(paths: &[PathBuf]) -> Result<Vec<Recording>, FrameError> {
    read_all_with(paths, &ReadOptions::default())
}

/// Reads several files that share one model with `options`: all must have the same width.
pub fn read_all_with(
    paths: &[PathBuf],
    options: &ReadOptions,
) -> Result<Vec<Recording>, FrameError> {
    let mut out: Vec<Recording> = Vec::with_capacity(paths.len());
    for p in paths {
        let r = Recording::read_with(p, options)?;
        if let Some(first) = out.first()
            && first.n_dims != r.n_dims
        {
            return Err(FrameError::WidthMismatch {
                path: p.clone(),
                first: first.path.clone(),
                expected: first.n_dims,
                found: r.n_dims,
            });
        }
        out.push(r);
    }
    Ok(out)
}

/// Reads a CSV file.
pub fn read_csv(path: &Path) -> Result<Recording, FrameError> {
    let text = std::fs::read_to_string(path).map_err(|source| FrameError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_csv(&text, path)
}

/// Parses CSV text (`path` names the source in errors).
pub fn parse_csv(text: &str, path: &Path) -> Result<Recording, FrameError> {
    let mut values = Vec::new();
    let mut n_dims = 0usize;
    let mut first_line = 0usize;
    let mut channels = None;
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if !seen_data && channels.is_none() && cells.iter().all(|c| c.parse::<f64>().is_err()) {
            // A header row: no cell of the first row is a number.
            n_dims = cells.len();
            first_line = line_no;
            channels = Some(cells.iter().map(|c| c.to_string()).collect());
            continue;
        }
        if n_dims == 0 {
            n_dims = cells.len();
            first_line = line_no;
        }
        if n_dims > MAX_CHANNELS {
            // Checked at the first row, header or data, before any frame is kept.
            return Err(FrameError::TooWide {
                path: path.to_path_buf(),
                found: n_dims,
                limit: MAX_CHANNELS,
            });
        }
        if cells.len() != n_dims {
            return Err(FrameError::Ragged {
                path: path.to_path_buf(),
                line: line_no,
                first_line,
                expected: n_dims,
                found: cells.len(),
            });
        }
        for (j, cell) in cells.iter().enumerate() {
            let v: f64 = cell.parse().map_err(|_| FrameError::NonNumeric {
                path: path.to_path_buf(),
                line: line_no,
                column: j + 1,
                cell: cell.to_string(),
            })?;
            if !v.is_finite() {
                return Err(FrameError::NonFinite {
                    path: path.to_path_buf(),
                    line: line_no,
                    column: j + 1,
                    cell: cell.to_string(),
                });
            }
            values.push(v);
        }
        seen_data = true;
    }
    if values.is_empty() {
        return Err(FrameError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(Recording {
        name: stem(path),
        path: path.to_path_buf(),
        n_dims,
        values,
        channels,
        frame_rate_hz: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("in.csv")
    }

    #[test]
    fn parses_with_and_without_header() {
        let r = parse_csv("1,2\n3,4.5\n", p()).unwrap();
        assert_eq!((r.n_frames(), r.n_dims), (2, 2));
        assert_eq!(r.frame(1), &[3.0, 4.5]);
        assert!(r.channels.is_none());
        let r = parse_csv("a, b\n1,2\n", p()).unwrap();
        assert_eq!(
            r.channels.as_deref(),
            Some(&["a".to_string(), "b".to_string()][..])
        );
        assert_eq!(r.n_frames(), 1);
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let e = parse_csv("1,2\n3,x\n", p()).unwrap_err();
        assert_eq!(e.to_string(), "in.csv:2: column 2: not a number: \"x\"");
        let e = parse_csv("1,2\n3\n", p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "in.csv:2: expected 2 values (as on line 1), found 1"
        );
        let e = parse_csv("1,2\nNaN,1\n", p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "in.csv:2: column 1: value is not finite (NaN)"
        );
        let e = parse_csv("1,inf\n", p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "in.csv:1: column 2: value is not finite (inf)"
        );
        let e = parse_csv("", p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "in.csv: no frames (the file is empty or holds only a header)"
        );
        let e = parse_csv("a,b\n", p()).unwrap_err();
        assert!(matches!(e, FrameError::Empty { .. }));
        let e = parse_csv("a,b\n1,2,3\n", p()).unwrap_err();
        assert!(
            matches!(
                e,
                FrameError::Ragged {
                    line: 2,
                    expected: 2,
                    found: 3,
                    ..
                }
            ),
            "{e}"
        );
    }
}
