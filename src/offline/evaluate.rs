//! Scoring segmentations against ground truth (`articulate eval`).
//!
//! - Frame labels: the Hamming error after the optimal one-to-one matching of predicted to true
//!   labels ([`Confusion::hamming`], Kuhn–Munkres; frames of unmatched labels are errors), the
//!   many-to-one error, and the numbers of distinct labels, pooled over all files (one confusion
//!   matrix over every frame, so a label means the same state in every file, as in the mocap6
//!   protocol of Fox et al.) and per file (each file matched on its own).
//! - Unit motions: events (JSON Lines with `start_frame`/`end_frame`) against true segments
//!   (`{"segments":[{"start":..,"end":..}]}`) by the seed study's concordance rate
//!   ([`unit_motion_scores`]); or keyword events (with `keyword`) against the runs of a labels
//!   file other than a background label, each run classed by its label: the same score and the
//!   identity-aware one, where a match counts only when the event's keyword maps to its run's
//!   class ([`labelled_unit_motion_scores`]).
//! - Words: a predicted word segmentation against gold words, boundary and token
//!   precision/recall/F ([`boundary_prf`], [`token_prf`]), documents one per line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::chunk::TextFormat;
use crate::frame::{FrameIndex, frame_index};
use crate::metrics::{
    Confusion, LabelledUnitMotionScore, Prf, Span, UnitMotionScore, boundary_prf,
    labelled_unit_motion_scores, token_prf, unit_motion_runs, unit_motion_scores,
    word_ends_of_spaced,
};

/// Errors of the evaluation inputs.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line of a file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A truth and a prediction disagree in length.
    #[error(
        "{truth} has {truth_frames} labels but {pred} has {pred_frames}: they must label the same frames"
    )]
    Length {
        /// The truth file.
        truth: PathBuf,
        /// Its labels.
        truth_frames: usize,
        /// The predicted file.
        pred: PathBuf,
        /// Its labels.
        pred_frames: usize,
    },
    /// A truth file has no prediction of the same stem.
    #[error("{truth} has no prediction {expected} (files are paired by stem)")]
    Missing {
        /// The truth file.
        truth: PathBuf,
        /// The predicted file looked for.
        expected: PathBuf,
    },
    /// Nothing to score.
    #[error("no label files to score: {what}")]
    Empty {
        /// Why.
        what: String,
    },
}

fn read_text(path: &Path) -> Result<String, EvalError> {
    std::fs::read_to_string(path).map_err(|source| EvalError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a `.labels` file: one integer per line (a final newline is optional).
pub fn read_labels(path: &Path) -> Result<Vec<i64>, EvalError> {
    let text = read_text(path)?;
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            line.trim().parse::<i64>().map_err(|_| EvalError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                message: format!("expected one integer label per line, found {line:?}"),
            })
        })
        .collect()
}

/// A truth file and the prediction for the same frames.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelPair {
    /// The name reported (the truth file's stem).
    pub name: String,
    /// The true labels' file.
    pub truth: PathBuf,
    /// The predicted labels' file.
    pub pred: PathBuf,
}

impl LabelPair {
    /// A pair named after the truth file's stem.
    pub fn new(truth: PathBuf, pred: PathBuf) -> Self {
        let name = truth.file_stem().map_or_else(
            || truth.display().to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        Self { name, truth, pred }
    }
}

/// Pairs every `<stem>.labels` of `truth_dir` with `pred_dir/<stem>.labels`, in stem order.
/// A truth file without its prediction is an error; predictions without truth are ignored.
pub fn pair_dirs(truth_dir: &Path, pred_dir: &Path) -> Result<Vec<LabelPair>, EvalError> {
    let entries = std::fs::read_dir(truth_dir).map_err(|source| EvalError::Read {
        path: truth_dir.to_path_buf(),
        source,
    })?;
    let mut stems = BTreeMap::new();
    for entry in entries {
        let path = entry
            .map_err(|source| EvalError::Read {
                path: truth_dir.to_path_buf(),
                source,
            })?
            .path();
        if path.extension().is_some_and(|e| e == "labels")
            && path.is_file()
            && let Some(stem) = path.file_stem()
        {
            stems.insert(stem.to_string_lossy().into_owned(), path);
        }
    }
    if stems.is_empty() {
        return Err(EvalError::Empty {
            what: format!("{} holds no .labels file", truth_dir.display()),
        });
    }
    stems
        .into_iter()
        .map(|(stem, truth)| {
            let pred = pred_dir.join(format!("{stem}.labels"));
            if pred.is_file() {
                Ok(LabelPair {
                    name: stem,
                    truth,
                    pred,
                })
            } else {
                Err(EvalError::Missing {
                    truth,
                    expected: pred,
                })
            }
        })
        .collect()
}

/// Label-agreement scores of one file or of all pooled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelScore {
    /// Hamming error after the optimal one-to-one matching (fraction of frames).
    pub hamming: f64,
    /// Many-to-one error (each predicted label mapped to its most frequent true label).
    pub many_to_one: f64,
    /// Distinct true labels.
    pub true_labels: usize,
    /// Distinct predicted labels.
    pub pred_labels: usize,
    /// Frames scored.
    pub frames: u64,
}

impl LabelScore {
    /// Scores two label sequences of equal length.
    pub fn of(truth: &[i64], pred: &[i64]) -> Self {
        let c = Confusion::new(truth, pred);
        Self {
            hamming: c.hamming(),
            many_to_one: c.many_to_one(),
            true_labels: c.truth_labels.len(),
            pred_labels: c.pred_labels.len(),
            frames: c.n_frames,
        }
    }
}

/// One file's line in a [`LabelReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileScore {
    /// The file's name (truth stem).
    pub name: String,
    /// Its scores, matched on its own.
    #[serde(flatten)]
    pub score: LabelScore,
}

/// Pooled and per-file label scores (the `eval --json` object).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelReport {
    /// Over all frames of all files, one matching.
    #[serde(flatten)]
    pub pooled: LabelScore,
    /// Each file on its own.
    pub per_file: Vec<FileScore>,
}

/// Scores label sequences already in memory: `(name, truth, pred)`, equal lengths per file.
pub fn score_labels(files: &[(String, Vec<i64>, Vec<i64>)]) -> LabelReport {
    let mut all_truth = Vec::new();
    let mut all_pred = Vec::new();
    let per_file = files
        .iter()
        .map(|(name, t, p)| {
            all_truth.extend_from_slice(t);
            all_pred.extend_from_slice(p);
            FileScore {
                name: name.clone(),
                score: LabelScore::of(t, p),
            }
        })
        .collect();
    LabelReport {
        pooled: LabelScore::of(&all_truth, &all_pred),
        per_file,
    }
}

/// Scores a segmentation's labels against the recordings' true labels where known (`None`
/// when no recording has them).
pub fn score_recordings(
    names: &[&str],
    truth: &[Option<Vec<i64>>],
    labels: &[Vec<u32>],
) -> Option<LabelReport> {
    let files: Vec<(String, Vec<i64>, Vec<i64>)> = names
        .iter()
        .zip(truth)
        .zip(labels)
        .filter_map(|((name, t), z)| {
            t.as_ref().map(|t| {
                let pred = z.iter().map(|&s| i64::from(s)).collect();
                (name.to_string(), t.clone(), pred)
            })
        })
        .collect();
    (!files.is_empty()).then(|| score_labels(&files))
}

/// Reads and scores the pairs.
pub fn evaluate_labels(pairs: &[LabelPair]) -> Result<LabelReport, EvalError> {
    if pairs.is_empty() {
        return Err(EvalError::Empty {
            what: "give --truth/--pred pairs or --truth-dir/--pred-dir".into(),
        });
    }
    let mut files = Vec::with_capacity(pairs.len());
    for pair in pairs {
        let truth = read_labels(&pair.truth)?;
        let pred = read_labels(&pair.pred)?;
        if truth.len() != pred.len() {
            return Err(EvalError::Length {
                truth: pair.truth.clone(),
                truth_frames: truth.len(),
                pred: pair.pred.clone(),
                pred_frames: pred.len(),
            });
        }
        files.push((pair.name.clone(), truth, pred));
    }
    Ok(score_labels(&files))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentsFile {
    segments: Vec<SegmentEntry>,
}

#[derive(Deserialize)]
struct SegmentEntry {
    start: FrameIndex,
    end: FrameIndex,
}

fn checked_span(
    path: &Path,
    line: usize,
    start: FrameIndex,
    end: FrameIndex,
) -> Result<Span, EvalError> {
    if end <= start {
        return Err(EvalError::Parse {
            path: path.to_path_buf(),
            line,
            message: format!("segment [{start}, {end}) is empty: end must exceed start"),
        });
    }
    Ok(Span { start, end })
}

/// A synthetic recording's truth file (`Synthetic::truth`, what `examples/make_synthetic`
/// writes beside its CSV): the planted occurrences are the true segments.
#[derive(Deserialize)]
struct TruthFile {
    planted: Vec<PlantedEntry>,
}

#[derive(Deserialize)]
struct PlantedEntry {
    start_frame: FrameIndex,
    end_frame: FrameIndex,
}

/// Reads true segments: `{"segments":[{"start":..,"end":..}, ..]}` (frames, end exclusive), or
/// a synthetic recording's truth file, whose `planted` occurrences (`start_frame`, `end_frame`)
/// are the segments.
pub fn read_segments(path: &Path) -> Result<Vec<Span>, EvalError> {
    let text = read_text(path)?;
    let parse_error = |e: serde_json::Error| EvalError::Parse {
        path: path.to_path_buf(),
        line: e.line(),
        message: format!(
            "expected {{\"segments\":[{{\"start\":..,\"end\":..}}]}} or a synthetic truth file \
             with \"planted\": {e}"
        ),
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(parse_error)?;
    let spans: Vec<(FrameIndex, FrameIndex)> = if value.get("planted").is_some() {
        let file: TruthFile = serde_json::from_value(value).map_err(parse_error)?;
        file.planted
            .iter()
            .map(|p| (p.start_frame, p.end_frame))
            .collect()
    } else {
        let file: SegmentsFile = serde_json::from_value(value).map_err(parse_error)?;
        file.segments.iter().map(|s| (s.start, s.end)).collect()
    };
    spans
        .into_iter()
        .map(|(start, end)| checked_span(path, 1, start, end))
        .collect()
}

/// The fields of an event line that scoring reads (`segment --events-out` and the daemon's
/// `events_jsonl` both write `keyword`).
#[derive(Deserialize)]
struct EventLine {
    start_frame: FrameIndex,
    end_frame: FrameIndex,
    keyword: Option<u32>,
    #[serde(default)]
    kind: crate::chunk::EventKind,
}

/// Each occurrence event of a JSON Lines file with its 1-based line, its frames and its keyword
/// if given (a bout's start and end events span repetitions, not one unit motion: left out).
fn read_event_lines(path: &Path) -> Result<Vec<(usize, Span, Option<u32>)>, EvalError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let e: EventLine = serde_json::from_str(line).map_err(|e| EvalError::Parse {
            path: path.to_path_buf(),
            line: i + 1,
            message: format!("expected an event object with start_frame and end_frame: {e}"),
        })?;
        let span = checked_span(path, i + 1, e.start_frame, e.end_frame)?;
        if e.kind == crate::chunk::EventKind::Occurrence {
            out.push((i + 1, span, e.keyword));
        }
    }
    Ok(out)
}

/// Reads unit-motion events from JSON Lines (`segment --events-out`, `listen --json`): each
/// non-blank line an object with at least `start_frame` and `end_frame` (end exclusive); bout
/// events (`kind` other than `occurrence`) are left out.
pub fn read_events(path: &Path) -> Result<Vec<Span>, EvalError> {
    Ok(read_event_lines(path)?
        .into_iter()
        .map(|(_, span, _)| span)
        .collect())
}

/// Reads both files and scores the events against the segments.
pub fn evaluate_events(
    segments: &Path,
    events: &Path,
    min_rc: f64,
) -> Result<UnitMotionScore, EvalError> {
    let truth = read_segments(segments)?;
    let found = read_events(events)?;
    Ok(unit_motion_scores(&truth, &found, min_rc))
}

/// Reads per-frame labels and keyword events and scores the events against the runs of labels
/// other than `background` ([`unit_motion_runs`]), with and without the keywords' identity
/// ([`labelled_unit_motion_scores`]). Every event needs a `keyword` and must end within the
/// labelled frames.
pub fn evaluate_labelled_events(
    labels: &Path,
    background: Option<i64>,
    events: &Path,
    min_rc: f64,
) -> Result<LabelledUnitMotionScore, EvalError> {
    let frames = read_labels(labels)?;
    let truth = unit_motion_runs(&frames, background);
    let found = read_event_lines(events)?
        .into_iter()
        .map(|(line, span, keyword)| {
            let parse_error = |message: String| EvalError::Parse {
                path: events.to_path_buf(),
                line,
                message,
            };
            let keyword = keyword.ok_or_else(|| {
                parse_error(
                    "the event has no keyword id (\"keyword\"): scoring against labels needs one"
                        .into(),
                )
            })?;
            if span.end > frame_index(frames.len()) {
                return Err(parse_error(format!(
                    "event [{}, {}) ends after the {} frames of {}",
                    span.start,
                    span.end,
                    frames.len(),
                    labels.display()
                )));
            }
            Ok((span, keyword))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(labelled_unit_motion_scores(&truth, &found, min_rc))
}

/// One document of a word-segmented file (the output formats of `articulate chunk`: chars with
/// spaces between words, or tokens with `|` between words): its letters and the exclusive end
/// of each word.
fn parse_words(line: &str, format: TextFormat) -> (Vec<String>, Vec<usize>) {
    match format {
        TextFormat::Chars => (
            line.chars()
                .filter(|c| !c.is_whitespace())
                .map(String::from)
                .collect(),
            word_ends_of_spaced(line),
        ),
        TextFormat::Tokens => {
            let (mut letters, mut ends) = (Vec::new(), Vec::new());
            for word in line.split('|') {
                let before = letters.len();
                letters.extend(word.split_whitespace().map(str::to_string));
                if letters.len() > before {
                    ends.push(letters.len());
                }
            }
            (letters, ends)
        }
    }
}

/// Boundary and token scores of a word segmentation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WordScore {
    /// Document-internal word boundaries.
    pub boundary: Prf,
    /// Word tokens (both ends right).
    pub token: Prf,
    /// Documents scored.
    pub documents: usize,
}

/// Reads gold and predicted words (one document per line, the same letters line by line) and
/// scores the prediction.
pub fn evaluate_words(
    gold: &Path,
    pred: &Path,
    format: TextFormat,
) -> Result<WordScore, EvalError> {
    let (gold_text, pred_text) = (read_text(gold)?, read_text(pred)?);
    let (g_lines, p_lines): (Vec<&str>, Vec<&str>) =
        (gold_text.lines().collect(), pred_text.lines().collect());
    if g_lines.len() != p_lines.len() {
        return Err(EvalError::Parse {
            path: pred.to_path_buf(),
            line: g_lines.len().min(p_lines.len()) + 1,
            message: format!(
                "{} documents here but {} in {}: one document per line in both",
                p_lines.len(),
                g_lines.len(),
                gold.display()
            ),
        });
    }
    let (mut g_ends, mut p_ends) = (Vec::new(), Vec::new());
    for (i, (g, p)) in g_lines.iter().zip(&p_lines).enumerate() {
        let (gl, ge) = parse_words(g, format);
        let (pl, pe) = parse_words(p, format);
        if gl != pl {
            return Err(EvalError::Parse {
                path: pred.to_path_buf(),
                line: i + 1,
                message: format!(
                    "the letters differ from line {} of {} ({} vs {} letters): only the word boundaries may differ",
                    i + 1,
                    gold.display(),
                    pl.len(),
                    gl.len()
                ),
            });
        }
        g_ends.push(ge);
        p_ends.push(pe);
    }
    Ok(WordScore {
        boundary: boundary_prf(&g_ends, &p_ends),
        token: token_prf(&g_ends, &p_ends),
        documents: g_ends.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn hand_worked_confusion_pooled_and_per_file() {
        // File a: truth 1 1 1 2 2, pred 7 7 8 8 8. Confusion rows (1, 2), cols (7, 8):
        // [[2, 1], [0, 2]]: best matching 1->7, 2->8 = 4 of 5, Hamming 0.2; many-to-one
        // 7->1 (2), 8->2 (2): 0.2.
        // File b: truth 1 2 2 2, pred 8 8 8 9, cols (8, 9): [[1, 0], [2, 1]]: matching
        // 1->9 (0) + 2->8 (2) = 2 or 1->8 (1) + 2->9 (1) = 2 of 4: 0.5;
        // many-to-one 8->2 (2), 9->2 (1): 0.25.
        let files = vec![
            ("a".to_string(), vec![1, 1, 1, 2, 2], vec![7, 7, 8, 8, 8]),
            ("b".to_string(), vec![1, 2, 2, 2], vec![8, 8, 8, 9]),
        ];
        let r = score_labels(&files);
        let a = &r.per_file[0].score;
        assert!((a.hamming - 0.2).abs() < 1e-15 && (a.many_to_one - 0.2).abs() < 1e-15);
        assert_eq!((a.true_labels, a.pred_labels, a.frames), (2, 2, 5));
        let b = &r.per_file[1].score;
        assert!((b.hamming - 0.5).abs() < 1e-15 && (b.many_to_one - 0.25).abs() < 1e-15);
        // Pooled: rows (1, 2), cols (7, 8, 9): [[2, 2, 0], [0, 4, 1]]: best 1->7 (2) + 2->8 (4)
        // = 6 of 9; many-to-one 7->1 (2), 8->2 (4), 9->2 (1) = 7 of 9.
        assert!((r.pooled.hamming - 3.0 / 9.0).abs() < 1e-15);
        assert!((r.pooled.many_to_one - 2.0 / 9.0).abs() < 1e-15);
        assert_eq!((r.pooled.true_labels, r.pooled.pred_labels), (2, 3));
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["per_file"][1]["name"], "b");
        assert!(json["hamming"].is_f64() && json["pred_labels"] == 3);
    }

    #[test]
    fn more_predicted_than_true_labels_count_the_unmatched_frames() {
        // Truth has 2 labels; the prediction splits each into two. Only one part of each true
        // label can be matched: 1 1 | 1 1 1 -> 5, 6 and 2 2 2 | 2 -> 7, 8: matched 3 + 3 = 6 of 9.
        let t = [1, 1, 1, 1, 1, 2, 2, 2, 2];
        let p = [5, 5, 6, 6, 6, 7, 7, 7, 8];
        let s = LabelScore::of(&t, &p);
        assert!((s.hamming - 3.0 / 9.0).abs() < 1e-15, "{}", s.hamming);
        // Many-to-one forgives the split entirely.
        assert_eq!(s.many_to_one, 0.0);
        assert_eq!((s.true_labels, s.pred_labels), (2, 4));
    }

    proptest! {
        #[test]
        fn label_report_is_invariant_under_renaming_predicted_labels(
            truth in proptest::collection::vec(0i64..5, 1..80),
            pred in proptest::collection::vec(0i64..7, 80),
            split in 0usize..80,
            shift in 0i64..1000,
            perm in Just((0..7i64).collect::<Vec<_>>()).prop_shuffle(),
        ) {
            let pred = pred[..truth.len()].to_vec();
            let renamed: Vec<i64> = pred.iter().map(|&p| perm[p as usize] * 3 + shift).collect();
            let cut = split.min(truth.len());
            let files = |p: &[i64]| vec![
                ("x".to_string(), truth[..cut].to_vec(), p[..cut].to_vec()),
                ("y".to_string(), truth[cut..].to_vec(), p[cut..].to_vec()),
            ];
            let a = score_labels(&files(&pred));
            let b = score_labels(&files(&renamed));
            prop_assert!((a.pooled.hamming - b.pooled.hamming).abs() < 1e-12);
            prop_assert!((a.pooled.many_to_one - b.pooled.many_to_one).abs() < 1e-12);
            for (x, y) in a.per_file.iter().zip(&b.per_file) {
                prop_assert!((x.score.hamming - y.score.hamming).abs() < 1e-12);
            }
            // Renaming the true labels does not change it either.
            let t2: Vec<i64> = truth.iter().map(|&t| 10 - t).collect();
            let c = LabelScore::of(&t2, &pred);
            prop_assert!((c.hamming - LabelScore::of(&truth, &pred).hamming).abs() < 1e-12);
        }
    }

    #[test]
    fn inputs_are_read_and_bad_lines_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let t = dir.path().join("t.labels");
        std::fs::write(&t, "1\n2\nx\n").unwrap();
        let err = read_labels(&t).unwrap_err().to_string();
        assert!(
            err.ends_with("t.labels:3: expected one integer label per line, found \"x\""),
            "{err}"
        );
        let s = dir.path().join("s.json");
        std::fs::write(
            &s,
            r#"{"segments":[{"start":0,"end":10},{"start":12,"end":30}]}"#,
        )
        .unwrap();
        assert_eq!(read_segments(&s).unwrap()[1], Span { start: 12, end: 30 });
        // A synthetic recording's own truth file: its planted occurrences.
        let synth = crate::synth::Synthetic::generate(&crate::synth::SynthSpec::default());
        std::fs::write(&s, serde_json::to_string(&synth.truth()).unwrap()).unwrap();
        assert_eq!(read_segments(&s).unwrap(), synth.planted_spans());
        std::fs::write(&s, r#"{"planted":[{"unit":0,"start_frame":4}]}"#).unwrap();
        let err = read_segments(&s).unwrap_err().to_string();
        assert!(err.contains("end_frame"), "{err}");
        std::fs::write(&s, r#"{"segmints":[]}"#).unwrap();
        let err = read_segments(&s).unwrap_err().to_string();
        assert!(err.contains("or a synthetic truth file"), "{err}");
        std::fs::write(&s, r#"{"segments":[{"start":5,"end":5}]}"#).unwrap();
        assert!(
            read_segments(&s)
                .unwrap_err()
                .to_string()
                .contains("is empty")
        );
        let e = dir.path().join("e.jsonl");
        std::fs::write(
            &e,
            "{\"stream\":0,\"keyword\":3,\"letters\":[1,2],\"start_frame\":1,\"end_frame\":9}\n\n{\"start_frame\":2}\n",
        )
        .unwrap();
        let err = read_events(&e).unwrap_err().to_string();
        assert!(
            err.contains("e.jsonl:3:") && err.contains("end_frame"),
            "{err}"
        );
    }

    #[test]
    fn words_in_both_formats_and_mismatched_letters() {
        let dir = tempfile::tempdir().unwrap();
        let g = dir.path().join("g.txt");
        let p = dir.path().join("p.txt");
        std::fs::write(&g, "ab c de\nxy\n").unwrap();
        std::fs::write(&p, "ab cde\nx y\n").unwrap();
        // (correct, predicted, gold) of the boundaries and of the tokens.
        let counts = |format| {
            let s = evaluate_words(&g, &p, format).unwrap();
            let (b, t) = (&s.boundary, &s.token);
            (
                (b.correct, b.predicted, b.gold),
                (t.correct, t.predicted, t.gold),
                s.documents,
            )
        };
        // Boundaries: gold {2, 3} and {}, predicted {2} and {1}: 1 of 2 predicted, 1 of 2 gold.
        // Tokens: gold (0,2),(2,3),(3,5),(0,2); predicted (0,2),(2,5),(0,1),(1,2).
        assert_eq!(counts(TextFormat::Chars), ((1, 2, 2), (1, 4, 4), 2));
        std::fs::write(&g, "10 7 | 14\n3\n").unwrap();
        std::fs::write(&p, "10 | 7 14\n3\n").unwrap();
        assert_eq!(counts(TextFormat::Tokens), ((0, 1, 1), (1, 3, 3), 2));
        std::fs::write(&p, "10 | 7 15\n3\n").unwrap();
        let err = evaluate_words(&g, &p, TextFormat::Tokens)
            .unwrap_err()
            .to_string();
        assert!(err.contains("p.txt:1: the letters differ"), "{err}");
        std::fs::write(&p, "10 | 7 14\n").unwrap();
        let err = evaluate_words(&g, &p, TextFormat::Tokens)
            .unwrap_err()
            .to_string();
        assert!(err.contains("1 documents here but 2"), "{err}");
    }

    #[test]
    fn directories_pair_by_stem_and_missing_predictions_are_named() {
        let truth = tempfile::tempdir().unwrap();
        let pred = tempfile::tempdir().unwrap();
        for (dir, stem) in [
            (&truth, "b"),
            (&truth, "a"),
            (&pred, "a"),
            (&pred, "b"),
            (&pred, "c"),
        ] {
            std::fs::write(dir.path().join(format!("{stem}.labels")), "1\n1\n").unwrap();
        }
        std::fs::write(truth.path().join("a.csv"), "0\n").unwrap();
        let pairs = pair_dirs(truth.path(), pred.path()).unwrap();
        assert_eq!(
            pairs.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        std::fs::write(pred.path().join("b.labels"), "1\n1\n2\n").unwrap();
        let err = evaluate_labels(&pairs).unwrap_err().to_string();
        assert!(
            err.contains("has 2 labels but") && err.contains("has 3"),
            "{err}"
        );
        std::fs::write(truth.path().join("d.labels"), "1\n").unwrap();
        let err = pair_dirs(truth.path(), pred.path())
            .unwrap_err()
            .to_string();
        assert!(err.contains("d.labels has no prediction"), "{err}");
    }
}
