//! Scores of segmentations.

// ---- Word segmentation scores (issue 3): boundary and token precision / recall / F. ----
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
