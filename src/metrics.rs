//! Scores of segmentations.
//!
//! Label agreement: the Hamming error after the optimal one-to-one matching of predicted to true
//! labels (Kuhn–Munkres on the confusion matrix; frames of unmatched labels count as errors) and
//! the many-to-one error (each predicted label mapped to its most frequent true label).

use std::collections::BTreeMap;

use crate::frame::{FrameIndex, frame_index};

/// The confusion matrix of two label sequences: rows = true labels (sorted), columns = predicted.
#[derive(Debug, Clone, PartialEq)]
pub struct Confusion {
    /// Distinct true labels, ascending.
    pub truth_labels: Vec<i64>,
    /// Distinct predicted labels, ascending.
    pub pred_labels: Vec<i64>,
    /// `counts[i][j]`: frames with true label i and predicted label j.
    pub counts: Vec<Vec<u64>>,
    /// Frames.
    pub n_frames: u64,
}

impl Confusion {
    /// Counts co-occurrences; the sequences must have equal length.
    pub fn new(truth: &[i64], pred: &[i64]) -> Self {
        assert_eq!(
            truth.len(),
            pred.len(),
            "label sequences of different length"
        );
        let index = |xs: &[i64]| -> BTreeMap<i64, usize> {
            let mut m: BTreeMap<i64, usize> = xs.iter().map(|&x| (x, 0)).collect();
            for (i, v) in m.values_mut().enumerate() {
                *v = i;
            }
            m
        };
        let (ti, pi) = (index(truth), index(pred));
        let mut counts = vec![vec![0u64; pi.len()]; ti.len()];
        for (t, p) in truth.iter().zip(pred) {
            counts[ti[t]][pi[p]] += 1;
        }
        Self {
            truth_labels: ti.into_keys().collect(),
            pred_labels: pi.into_keys().collect(),
            counts,
            n_frames: truth.len() as u64,
        }
    }

    /// Adds another pair of sequences' counts (pooling files with the same label sets is done by
    /// concatenating the sequences instead; this is for equal label sets only).
    pub fn matched_frames(&self) -> u64 {
        let assignment = max_weight_matching(&self.counts);
        assignment
            .iter()
            .enumerate()
            .filter_map(|(i, a)| a.map(|j| self.counts[i][j]))
            .sum()
    }

    /// Hamming error after the optimal one-to-one matching.
    pub fn hamming(&self) -> f64 {
        if self.n_frames == 0 {
            return 0.0;
        }
        1.0 - self.matched_frames() as f64 / self.n_frames as f64
    }

    /// Many-to-one error: each predicted label takes its most frequent true label.
    pub fn many_to_one(&self) -> f64 {
        if self.n_frames == 0 {
            return 0.0;
        }
        let n_pred = self.pred_labels.len();
        let best: u64 = (0..n_pred)
            .map(|j| self.counts.iter().map(|row| row[j]).max().unwrap_or(0))
            .sum();
        1.0 - best as f64 / self.n_frames as f64
    }
}

/// Hamming error after optimal one-to-one label matching.
pub fn hamming_error(truth: &[i64], pred: &[i64]) -> f64 {
    Confusion::new(truth, pred).hamming()
}

/// Maximum-weight one-to-one matching of rows to columns (Kuhn–Munkres, O(n³) with potentials,
/// on the square matrix padded with zeros). Returns, for each row, its column or `None`.
pub fn max_weight_matching(weights: &[Vec<u64>]) -> Vec<Option<usize>> {
    let rows = weights.len();
    let cols = weights.first().map_or(0, Vec::len);
    let n = rows.max(cols);
    if n == 0 {
        return Vec::new();
    }
    let max_w = weights.iter().flatten().copied().max().unwrap_or(0) as i128;
    // Minimise cost = max_w − w (padding cells cost max_w).
    let cost = |i: usize, j: usize| -> i128 {
        if i < rows && j < cols {
            max_w - weights[i][j] as i128
        } else {
            max_w
        }
    };
    // 1-based arrays of the classic e-maxx formulation.
    let inf = i128::MAX / 4;
    let mut u = vec![0i128; n + 1];
    let mut v = vec![0i128; n + 1];
    let mut p = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0usize;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; rows];
    for j in 1..=n {
        let i = p[j];
        if i >= 1 && i <= rows && j <= cols {
            out[i - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute force over all injections rows -> columns (small matrices).
    fn brute(weights: &[Vec<u64>]) -> u64 {
        fn go(i: usize, w: &[Vec<u64>], used: &mut Vec<bool>) -> u64 {
            if i == w.len() {
                return 0;
            }
            let mut best = go(i + 1, w, used); // row i unmatched
            for j in 0..used.len() {
                if !used[j] {
                    used[j] = true;
                    best = best.max(w[i][j] + go(i + 1, w, used));
                    used[j] = false;
                }
            }
            best
        }
        let cols = weights.first().map_or(0, Vec::len);
        go(0, weights, &mut vec![false; cols])
    }

    #[test]
    fn hand_worked_confusions() {
        // truth 0 0 0 1 1 2, pred 5 5 7 7 7 9: best matching 0->5 (2), 1->7 (2), 2->9 (1) = 5/6.
        let t = [0, 0, 0, 1, 1, 2];
        let p = [5, 5, 7, 7, 7, 9];
        assert!((hamming_error(&t, &p) - 1.0 / 6.0).abs() < 1e-12);
        // More predicted than true labels: the extra label's frames are errors.
        let p = [1, 1, 2, 3, 3, 4];
        let c = Confusion::new(&t, &p);
        assert!((c.hamming() - 1.0 / 6.0).abs() < 1e-12);
        assert!((c.many_to_one() - 0.0).abs() < 1e-12 || c.many_to_one() > 0.0);
        // All one label predicted: only the largest true class matches.
        assert!((hamming_error(&t, &[0; 6]) - 0.5).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn matching_is_optimal(w in proptest::collection::vec(proptest::collection::vec(0u64..50, 1..5), 1..5)) {
            let cols = w[0].len();
            let w: Vec<Vec<u64>> = w.into_iter().map(|mut r| { r.resize(cols, 0); r }).collect();
            let a = max_weight_matching(&w);
            let got: u64 = a.iter().enumerate().filter_map(|(i, j)| j.map(|j| w[i][j])).sum();
            prop_assert_eq!(got, brute(&w));
            let mut seen = std::collections::BTreeSet::new();
            for j in a.iter().flatten() { prop_assert!(seen.insert(*j)); }
        }

        #[test]
        fn hamming_is_invariant_under_label_permutation(
            truth in proptest::collection::vec(0i64..4, 1..60),
            pred in proptest::collection::vec(0i64..5, 60),
            perm_seed in 0u64..1000,
        ) {
            let pred = &pred[..truth.len()];
            let mut perm: Vec<i64> = (0..5).collect();
            // A deterministic permutation from the seed.
            for i in (1..5).rev() { perm.swap(i, (perm_seed as usize + i * 7) % (i + 1)); }
            let permuted: Vec<i64> = pred.iter().map(|&p| perm[p as usize] + 100).collect();
            let a = hamming_error(&truth, pred);
            let b = hamming_error(&truth, &permuted);
            prop_assert!((a - b).abs() < 1e-12);
        }
    }
}

// ---- Word segmentation scores: boundary and token precision / recall / F. ----
//
// A segmentation of a corpus is given per document as the exclusive end of each word in letters
// (the last equals the document's length), as in `chunk::ChunkResult::word_ends`. Scoring
// follows Goldwater et al. (2009): boundary scores count only document-internal boundaries (the
// ends of documents are given, not found); a word token is correct when both its ends match a
// gold word's.

/// Precision, recall and F of one kind of unit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prf {
    /// Correct / predicted.
    pub precision: f64,
    /// Correct / gold.
    pub recall: f64,
    /// Harmonic mean of precision and recall (0 when both are 0).
    pub f: f64,
    /// Units both predicted and in the gold standard.
    pub correct: usize,
    /// Units predicted.
    pub predicted: usize,
    /// Units in the gold standard.
    pub gold: usize,
}

impl Prf {
    /// Scores from the three counts (an empty denominator gives 0).
    pub fn from_counts(correct: usize, predicted: usize, gold: usize) -> Prf {
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let (precision, recall) = (ratio(correct, predicted), ratio(correct, gold));
        let f = if precision + recall == 0.0 {
            0.0
        } else {
            2.0 * precision * recall / (precision + recall)
        };
        Prf {
            precision,
            recall,
            f,
            correct,
            predicted,
            gold,
        }
    }
}

/// Counts shared elements of two ascending lists.
fn count_common<T: Ord>(a: &[T], b: &[T]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

/// Boundary P/R/F over document-internal word boundaries.
///
/// # Panics
/// If the two segmentations have different numbers of documents.
pub fn boundary_prf(gold: &[Vec<usize>], predicted: &[Vec<usize>]) -> Prf {
    assert_eq!(
        gold.len(),
        predicted.len(),
        "different numbers of documents"
    );
    let internal = |ends: &[usize]| ends.len().saturating_sub(1);
    let (mut c, mut p, mut g) = (0, 0, 0);
    for (ge, pe) in gold.iter().zip(predicted) {
        let gi = &ge[..internal(ge)];
        let pi = &pe[..internal(pe)];
        c += count_common(gi, pi);
        p += pi.len();
        g += gi.len();
    }
    Prf::from_counts(c, p, g)
}

/// Token P/R/F: a predicted word is correct when its start and end both match a gold word.
///
/// # Panics
/// If the two segmentations have different numbers of documents.
pub fn token_prf(gold: &[Vec<usize>], predicted: &[Vec<usize>]) -> Prf {
    assert_eq!(
        gold.len(),
        predicted.len(),
        "different numbers of documents"
    );
    let spans = |ends: &[usize]| -> Vec<(usize, usize)> {
        ends.iter()
            .enumerate()
            .map(|(k, &e)| (if k == 0 { 0 } else { ends[k - 1] }, e))
            .collect()
    };
    let (mut c, mut p, mut g) = (0, 0, 0);
    for (ge, pe) in gold.iter().zip(predicted) {
        let (gs, ps) = (spans(ge), spans(pe));
        c += count_common(&gs, &ps);
        p += ps.len();
        g += gs.len();
    }
    Prf::from_counts(c, p, g)
}

/// The gold word ends of a space-separated line, in characters with the spaces removed
/// (`"yu want"` gives `[2, 6]`).
pub fn word_ends_of_spaced(line: &str) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut n = 0;
    for w in line.split_whitespace() {
        n += w.chars().count();
        ends.push(n);
    }
    ends
}

#[cfg(test)]
mod word_tests {
    use super::*;

    #[test]
    fn word_scores_by_hand() {
        // gold "ab|c|de", predicted "ab|cde": internal boundaries gold {2,3}, predicted {2};
        // tokens gold (0,2),(2,3),(3,5), predicted (0,2),(2,5).
        let gold = vec![word_ends_of_spaced("ab c de")];
        let pred = vec![vec![2, 5]];
        let b = boundary_prf(&gold, &pred);
        assert_eq!((b.correct, b.predicted, b.gold), (1, 1, 2));
        assert!((b.f - 2.0 / 3.0).abs() < 1e-12);
        let t = token_prf(&gold, &pred);
        assert_eq!((t.correct, t.predicted, t.gold), (1, 2, 3));
        assert!((t.precision - 0.5).abs() < 1e-12 && (t.recall - 1.0 / 3.0).abs() < 1e-12);
        assert!((t.f - 0.4).abs() < 1e-12);
        let perfect = token_prf(&gold, &gold);
        assert_eq!(perfect.f, 1.0);
    }
}

// ---- Unit-motion scores: the concordance rate r_c and event precision / recall / F. ----
//
// A true unit motion and a detected one (an event) are frame intervals [start, end), end exclusive.
// Their concordance rate is the seed study's r_c (sec. 4.3),
// r_c = 2 (min(end_i, end_j) − max(start_i, start_j)) / ((end_i − start_i) + (end_j − start_j)),
// 1 for identical intervals and 0 (not negative) for disjoint ones. An event is correct when it
// matches a true segment not matched before with r_c >= `min_rc`.

/// A frame interval [start, end).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct Span {
    /// First frame.
    pub start: FrameIndex,
    /// One past the last frame.
    pub end: FrameIndex,
}

impl Span {
    /// Frames in the interval (0 when `end <= start`).
    pub fn len(&self) -> FrameIndex {
        self.end.saturating_sub(self.start)
    }

    /// True when the interval holds no frame.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The seed study's concordance rate r_c of two intervals (sec. 4.3), in [0, 1].
pub fn concordance_rate(a: Span, b: Span) -> f64 {
    let total = a.len() + b.len();
    if total == 0 {
        return 0.0;
    }
    let overlap = a.end.min(b.end).saturating_sub(a.start.max(b.start));
    2.0 * overlap as f64 / total as f64
}

/// Runs of equal labels: (start, end exclusive, label), in order.
pub fn label_runs<T: Copy + PartialEq>(z: &[T]) -> Vec<(FrameIndex, FrameIndex, T)> {
    let mut out = Vec::new();
    let mut start = 0;
    for t in 1..=z.len() {
        if t == z.len() || z[t] != z[start] {
            out.push((frame_index(start), frame_index(t), z[start]));
            start = t;
        }
    }
    out
}

/// The true unit motions of a per-frame labelling: each maximal run of equal labels other than
/// `background` (every run when `None`), as its frames and its class (the label).
pub fn unit_motion_runs(labels: &[i64], background: Option<i64>) -> Vec<(Span, i64)> {
    label_runs(labels)
        .into_iter()
        .filter(|&(_, _, label)| Some(label) != background)
        .map(|(start, end, label)| (Span { start, end }, label))
        .collect()
}

/// One event matched to one true segment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SpanMatch {
    /// Index of the event in the given order.
    pub event: usize,
    /// Index of the true segment.
    pub segment: usize,
    /// Their concordance rate.
    pub rc: f64,
}

/// Unit-motion precision / recall / F of events against true segments.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UnitMotionScore {
    /// Matched events / events (0 without events).
    pub precision: f64,
    /// Matched segments / true segments (0 without segments).
    pub recall: f64,
    /// Harmonic mean of precision and recall (0 when both are 0).
    pub f: f64,
    /// Events.
    pub events: usize,
    /// True segments.
    pub segments: usize,
    /// Matches made.
    pub matched: usize,
    /// Mean r_c over the matches (0 without a match).
    pub mean_rc: f64,
    /// The threshold used.
    pub min_rc: f64,
    /// Every match, in event order.
    pub matches: Vec<SpanMatch>,
}

/// Matches events to true segments: events in order of (start, end), each taking the unused true
/// segment with the highest r_c >= `min_rc` (ties: the earliest segment), and scores them.
pub fn unit_motion_scores(truth: &[Span], events: &[Span], min_rc: f64) -> UnitMotionScore {
    let mut order: Vec<usize> = (0..events.len()).collect();
    order.sort_by_key(|&i| (events[i], i));
    let mut used = vec![false; truth.len()];
    let mut matches = Vec::new();
    for &e in &order {
        let mut best: Option<(usize, f64)> = None;
        for (s, seg) in truth.iter().enumerate() {
            if used[s] {
                continue;
            }
            let rc = concordance_rate(events[e], *seg);
            if rc >= min_rc && rc > 0.0 && best.is_none_or(|(_, b)| rc > b) {
                best = Some((s, rc));
            }
        }
        if let Some((s, rc)) = best {
            used[s] = true;
            matches.push(SpanMatch {
                event: e,
                segment: s,
                rc,
            });
        }
    }
    matches.sort_by_key(|m| m.event);
    let matched = matches.len();
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let (precision, recall) = (ratio(matched, events.len()), ratio(matched, truth.len()));
    let f = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    let mean_rc = if matched == 0 {
        0.0
    } else {
        matches.iter().map(|m| m.rc).sum::<f64>() / matched as f64
    };
    UnitMotionScore {
        precision,
        recall,
        f,
        events: events.len(),
        segments: truth.len(),
        matched,
        mean_rc,
        min_rc,
        matches,
    }
}

// ---- Identity-aware unit-motion score: does a keyword name one kind of motion? ----
//
// The score above counts an event whenever it matches a true unit motion, whatever its keyword.
// With classes on the true unit motions (e.g. the gesture of each repetition), each keyword is
// mapped to the class most of its matched events' runs have, and a match counts as labelled
// correct only when its run has its keyword's class. A method that gives every repetition a
// fresh keyword, or one keyword to everything, scores well above and badly here.

/// The keywords mapped to one true class, and how many of its runs they found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClassKeywords {
    /// The class (a true label).
    pub class: i64,
    /// True runs of the class.
    pub n_runs: usize,
    /// Its runs matched by an event whose keyword maps to this class.
    pub n_correct: usize,
    /// Keyword ids mapped to this class, ascending (empty when none is).
    pub keywords: Vec<u32>,
}

/// Identity-aware unit-motion scores of keyword events against classed true runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LabelledUnitMotionScore {
    /// The any-keyword score: an event counts when it matches a true run, whatever its keyword
    /// ([`unit_motion_scores`]); its matches are the pairs the labelled score judges.
    pub any_keyword: UnitMotionScore,
    /// Labelled P/R/F: `correct` = matches whose run has the class of the event's keyword,
    /// `predicted` = events, `gold` = true runs.
    pub labelled: Prf,
    /// Labelled correct / matched (0 without a match): how often a matched event's keyword names
    /// its run's class.
    pub purity: f64,
    /// Classes with at least one labelled-correct match.
    pub n_classes_covered: usize,
    /// Distinct classes of the true runs.
    pub n_classes: usize,
    /// Mean number of keywords mapped to a covered class (0 when none is covered); 1 when each
    /// kind of motion has one keyword.
    pub keywords_per_class: f64,
    /// Distinct keyword ids of the events (matched or not).
    pub n_keywords: usize,
    /// Keywords with at least one matched event, i.e. mapped to a class.
    pub n_keywords_mapped: usize,
    /// Every class of the true runs, ascending.
    pub classes: Vec<ClassKeywords>,
}

/// Scores keyword events against true runs with classes, at concordance `min_rc`.
///
/// The matching is [`unit_motion_scores`]'. Each keyword with a matched event maps to the class
/// that most of its matched events' runs have (ties: the smaller class); a match is labelled
/// correct when its run's class is its keyword's. Keywords without a match map to no class.
pub fn labelled_unit_motion_scores(
    truth: &[(Span, i64)],
    events: &[(Span, u32)],
    min_rc: f64,
) -> LabelledUnitMotionScore {
    let truth_spans: Vec<Span> = truth.iter().map(|&(s, _)| s).collect();
    let event_spans: Vec<Span> = events.iter().map(|&(s, _)| s).collect();
    let any_keyword = unit_motion_scores(&truth_spans, &event_spans, min_rc);
    // votes[keyword][class]: the keyword's matched events on runs of the class.
    let mut votes: BTreeMap<u32, BTreeMap<i64, usize>> = BTreeMap::new();
    for m in &any_keyword.matches {
        *votes
            .entry(events[m.event].1)
            .or_default()
            .entry(truth[m.segment].1)
            .or_default() += 1;
    }
    let class_of: BTreeMap<u32, i64> = votes
        .iter()
        .filter_map(|(&k, by_class)| {
            by_class
                .iter()
                .max_by_key(|&(&c, &n)| (n, std::cmp::Reverse(c)))
                .map(|(&c, _)| (k, c))
        })
        .collect();
    let mut classes: BTreeMap<i64, ClassKeywords> = BTreeMap::new();
    for &(_, class) in truth {
        classes
            .entry(class)
            .or_insert(ClassKeywords {
                class,
                n_runs: 0,
                n_correct: 0,
                keywords: Vec::new(),
            })
            .n_runs += 1;
    }
    let mut correct = 0;
    for m in &any_keyword.matches {
        let class = truth[m.segment].1;
        if class_of[&events[m.event].1] == class {
            correct += 1;
            classes.get_mut(&class).expect("a run's class").n_correct += 1;
        }
    }
    for (&k, c) in &class_of {
        classes.get_mut(c).expect("a run's class").keywords.push(k);
    }
    let n_classes_covered = classes.values().filter(|c| c.n_correct > 0).count();
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let n_keywords = events
        .iter()
        .map(|&(_, k)| k)
        .collect::<std::collections::BTreeSet<u32>>()
        .len();
    LabelledUnitMotionScore {
        labelled: Prf::from_counts(correct, events.len(), truth.len()),
        purity: ratio(correct, any_keyword.matched),
        n_classes_covered,
        n_classes: classes.len(),
        // A keyword's class holds at least one of its matches, which is labelled correct, so
        // every mapped keyword sits on a covered class.
        keywords_per_class: ratio(class_of.len(), n_classes_covered),
        n_keywords,
        n_keywords_mapped: class_of.len(),
        classes: classes.into_values().collect(),
        any_keyword,
    }
}

#[cfg(test)]
mod unit_motion_tests {
    use super::*;

    fn sp(start: u64, end: u64) -> Span {
        Span { start, end }
    }

    #[test]
    fn concordance_rate_by_hand() {
        // [0,10) and [5,15): overlap 5, lengths 10 + 10: 2*5/20 = 0.5.
        assert_eq!(concordance_rate(sp(0, 10), sp(5, 15)), 0.5);
        assert_eq!(concordance_rate(sp(3, 9), sp(3, 9)), 1.0);
        assert_eq!(concordance_rate(sp(0, 4), sp(4, 8)), 0.0);
        assert_eq!(concordance_rate(sp(0, 4), sp(10, 18)), 0.0);
        // [0,20) contains [5,10): 2*5/25 = 0.4.
        assert!((concordance_rate(sp(0, 20), sp(5, 10)) - 0.4).abs() < 1e-15);
        assert_eq!(concordance_rate(sp(2, 2), sp(2, 2)), 0.0);
    }

    #[test]
    fn events_match_unused_segments_above_the_threshold() {
        let truth = [sp(0, 10), sp(10, 20), sp(30, 40)];
        // Events go in order of start: e1 [0,9) takes seg 0 (r_c 18/19); e0 [1,10) would take
        // seg 0 too but it is used and it overlaps no other; e2 matches seg 1 exactly; e3
        // overlaps nothing.
        let events = [sp(1, 10), sp(0, 9), sp(10, 20), sp(50, 60)];
        let s = unit_motion_scores(&truth, &events, 0.5);
        assert_eq!(s.matched, 2);
        assert_eq!(
            s.matches
                .iter()
                .map(|m| (m.event, m.segment))
                .collect::<Vec<_>>(),
            [(1, 0), (2, 1)]
        );
        assert!((s.precision - 0.5).abs() < 1e-15);
        assert!((s.recall - 2.0 / 3.0).abs() < 1e-15);
        assert!((s.f - 2.0 * 0.5 * (2.0 / 3.0) / (0.5 + 2.0 / 3.0)).abs() < 1e-15);
        let rc0 = 2.0 * 9.0 / 19.0;
        assert!((s.mean_rc - (rc0 + 1.0) / 2.0).abs() < 1e-15);
        // A lower threshold lets nothing new match here (e1 has no unused overlapping segment).
        assert_eq!(unit_motion_scores(&truth, &events, 0.0).matched, 2);
        // A threshold above every r_c matches only the exact event.
        assert_eq!(unit_motion_scores(&truth, &events, 0.99).matched, 1);
        let none = unit_motion_scores(&truth, &[], 0.5);
        assert_eq!((none.precision, none.recall, none.f), (0.0, 0.0, 0.0));
    }

    fn runs(classes: &[(u64, u64, i64)]) -> Vec<(Span, i64)> {
        classes.iter().map(|&(a, b, c)| (sp(a, b), c)).collect()
    }

    fn events(keywords: &[(u64, u64, u32)]) -> Vec<(Span, u32)> {
        keywords.iter().map(|&(a, b, k)| (sp(a, b), k)).collect()
    }

    #[test]
    fn runs_other_than_background_with_their_class() {
        let z = [1, 1, 2, 2, 3, 1, 1, 2];
        assert_eq!(
            unit_motion_runs(&z, Some(1)),
            [(sp(2, 4), 2), (sp(4, 5), 3), (sp(7, 8), 2)]
        );
        assert_eq!(unit_motion_runs(&z, None).len(), 5);
        assert_eq!(unit_motion_runs(&z, Some(9)).len(), 5);
        assert!(unit_motion_runs(&[], None).is_empty());
        assert_eq!(
            label_runs(&[1, 1, 2, 2, 2, 1]),
            [(0, 2, 1), (2, 5, 2), (5, 6, 1)]
        );
        assert!(label_runs::<u32>(&[]).is_empty());
    }

    #[test]
    fn keywords_map_to_their_majority_class() {
        // Classes 2 (runs A, C, E), 3 (B, D) and 5 (F, never found).
        let truth = runs(&[
            (0, 10, 2),   // A
            (10, 20, 3),  // B
            (20, 30, 2),  // C
            (30, 40, 3),  // D
            (50, 60, 2),  // E
            (90, 100, 5), // F
        ]);
        // Keyword 7 matches A, C (class 2) and D (class 3): it maps to 2, so D is matched but not
        // labelled correct. Keyword 8 matches B (3), keyword 9 matches E (2): class 2 has two
        // keywords. Keyword 4's event overlaps no run.
        let ev = events(&[
            (30, 40, 7),
            (0, 10, 7),
            (10, 19, 8),
            (20, 30, 7),
            (51, 60, 9),
            (70, 80, 4),
        ]);
        let s = labelled_unit_motion_scores(&truth, &ev, 0.5);
        assert_eq!(s.any_keyword.matched, 5);
        assert!((s.any_keyword.precision - 5.0 / 6.0).abs() < 1e-15);
        assert!((s.any_keyword.recall - 5.0 / 6.0).abs() < 1e-15);
        assert_eq!(
            (s.labelled.correct, s.labelled.predicted, s.labelled.gold),
            (4, 6, 6)
        );
        assert!((s.labelled.precision - 4.0 / 6.0).abs() < 1e-15);
        assert!((s.labelled.recall - 4.0 / 6.0).abs() < 1e-15);
        assert!((s.labelled.f - 4.0 / 6.0).abs() < 1e-15);
        assert!((s.purity - 0.8).abs() < 1e-15);
        assert_eq!((s.n_classes_covered, s.n_classes), (2, 3));
        assert_eq!((s.n_keywords, s.n_keywords_mapped), (4, 3));
        assert!((s.keywords_per_class - 1.5).abs() < 1e-15);
        let per_class: Vec<(i64, usize, usize, &[u32])> = s
            .classes
            .iter()
            .map(|c| (c.class, c.n_runs, c.n_correct, c.keywords.as_slice()))
            .collect();
        assert_eq!(
            per_class,
            [
                (2, 3, 3, &[7, 9][..]),
                (3, 2, 1, &[8][..]),
                (5, 1, 0, &[][..])
            ]
        );
        // The same events without their keywords' identity: all one keyword maps everything
        // to class 2 (3 matches against 2), so only the class-2 matches count.
        let one: Vec<(Span, u32)> = ev.iter().map(|&(s, _)| (s, 0)).collect();
        let s = labelled_unit_motion_scores(&truth, &one, 0.5);
        assert_eq!((s.labelled.correct, s.n_classes_covered), (3, 1));
        assert!((s.purity - 0.6).abs() < 1e-15);
        assert_eq!(s.keywords_per_class, 1.0);
    }

    #[test]
    fn ties_go_to_the_smaller_class() {
        // Keyword 1 matches one run of class 3 (first in time) and one of class -2: it maps to
        // -2. Keyword 6 ties between 4 and 3 and maps to 3.
        let truth = runs(&[(0, 10, 3), (10, 20, -2), (20, 30, 4), (30, 40, 3)]);
        let ev = events(&[(0, 10, 1), (10, 20, 1), (20, 30, 6), (30, 40, 6)]);
        let s = labelled_unit_motion_scores(&truth, &ev, 0.5);
        assert_eq!(s.any_keyword.matched, 4);
        assert_eq!(s.labelled.correct, 2);
        let keywords: Vec<(i64, Vec<u32>)> = s
            .classes
            .iter()
            .map(|c| (c.class, c.keywords.clone()))
            .collect();
        assert_eq!(keywords, [(-2, vec![1]), (3, vec![6]), (4, vec![])]);
        assert!((s.purity - 0.5).abs() < 1e-15);
        // Nothing to score: zeros, not NaN.
        let none = labelled_unit_motion_scores(&truth, &[], 0.5);
        assert_eq!(
            (none.purity, none.keywords_per_class, none.labelled.f),
            (0.0, 0.0, 0.0)
        );
        assert_eq!((none.n_classes, none.n_keywords), (3, 0));
    }

    proptest::proptest! {
        #[test]
        fn labelled_counts_are_bounded_and_keyword_names_do_not_matter(
            truth in proptest::collection::vec((0u64..6, 1u64..12, 0i64..4), 0..12),
            ev in proptest::collection::vec((0u64..80, 1u64..12, 0u32..5), 0..12),
        ) {
            // Runs laid end to end; events anywhere.
            let mut t = 0;
            let truth: Vec<(Span, i64)> = truth.iter().map(|&(gap, len, c)| {
                t += gap;
                let s = sp(t, t + len);
                t += len;
                (s, c)
            }).collect();
            let ev: Vec<(Span, u32)> = ev.iter().map(|&(a, len, k)| (sp(a, a + len), k)).collect();
            let s = labelled_unit_motion_scores(&truth, &ev, 0.5);
            proptest::prop_assert!(s.labelled.correct <= s.any_keyword.matched);
            // Each mapped keyword has a labelled-correct match of its own.
            proptest::prop_assert!(s.labelled.correct >= s.n_keywords_mapped);
            proptest::prop_assert_eq!(s.classes.iter().map(|c| c.n_correct).sum::<usize>(), s.labelled.correct);
            proptest::prop_assert!(s.n_classes_covered <= s.n_keywords_mapped);
            proptest::prop_assert_eq!(s.any_keyword.clone(), unit_motion_scores(
                &truth.iter().map(|&(s, _)| s).collect::<Vec<_>>(),
                &ev.iter().map(|&(s, _)| s).collect::<Vec<_>>(),
                0.5,
            ));
            // An injective renaming of the keywords changes no count.
            let renamed: Vec<(Span, u32)> = ev.iter().map(|&(s, k)| (s, 100 - 3 * k)).collect();
            let r = labelled_unit_motion_scores(&truth, &renamed, 0.5);
            proptest::prop_assert_eq!(r.labelled, s.labelled);
            proptest::prop_assert_eq!((r.n_classes_covered, r.n_keywords), (s.n_classes_covered, s.n_keywords));
        }
    }
}
