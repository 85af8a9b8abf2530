//! Recordings read from files: a T x D matrix of frames (row-major f64) with its source.
//!
//! CSV: one frame per row, comma-separated numbers; an optional header row (no cell a number)
//! names the channels. Errors name the file, line and column.

use std::path::{Path, PathBuf};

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
    #[error("{path}: unknown input format (expected .csv)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

/// One recording: frames x channels, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The file's stem (names outputs such as `<stem>.labels`).
    pub name: String,
    /// Where it came from.
    pub path: PathBuf,
    /// Channels per frame, D.
    pub n_dims: usize,
    /// T x D values, row-major.
    pub values: Vec<f64>,
    /// Channel names from a header row, if any.
    pub channels: Option<Vec<String>>,
    /// Frame rate given by the file itself (CSV carries none).
    pub frame_rate_hz: Option<f64>,
}

impl Recording {
    /// T, the number of frames.
    pub fn n_frames(&self) -> usize {
        self.values.len().checked_div(self.n_dims).unwrap_or(0)
    }

    /// Frame `t` as a slice of D values.
    pub fn frame(&self, t: usize) -> &[f64] {
        &self.values[t * self.n_dims..(t + 1) * self.n_dims]
    }

    /// Reads a file by its extension (CSV today).
    pub fn read(path: &Path) -> Result<Self, FrameError> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("csv") | Some("txt") | None => read_csv(path),
            _ => Err(FrameError::UnknownFormat {
                path: path.to_path_buf(),
            }),
        }
    }
}

/// Reads several files that share one model: all must have the same width.
pub fn read_all(paths: &[PathBuf]) -> Result<Vec<Recording>, FrameError> {
    let mut out: Vec<Recording> = Vec::with_capacity(paths.len());
    for p in paths {
        let r = Recording::read(p)?;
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
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording")
        .to_string();
    Ok(Recording {
        name,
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
