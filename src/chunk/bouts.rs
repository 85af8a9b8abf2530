//! Repetition bouts: "jumping jacks x 7" as one event.
//!
//! People repeat motions (waving, stirring, exercise), and a repeated unit motion is one
//! behaviour, not a stream of unrelated events. Two sources of bouts:
//!
//! - **Repeated keywords** ([`BoutTracker`]): consecutive occurrences of one keyword, or of a
//!   short cycle of keywords ("A B A B ..."), each gap at most `max_gap_ratio` times the mean
//!   duration of the two occurrences around it. A bout starts when the second repetition is
//!   decided and ends at the first occurrence that does not continue it, or when the decided
//!   frames pass the last repetition by more than the gap allowed and two of its lengths (a
//!   next repetition up to twice as long would have been decided by then). An occurrence whose letters
//!   are a shorter word repeated k times ([`repeated_root`]) counts as k repetitions of it.
//! - **Periodic runs** ([`run_cycle`]): a periodic motion that the model labels as one long
//!   state run. A letter's run of at least `min_run_s` seconds whose frames correlate with
//!   themselves one cycle later (`min_autocorrelation`, each frame centred on the run's mean,
//!   after the correlation has dipped below 0: a centred periodic signal's autocovariance
//!   averages 0 over a cycle, a drift's does not) is a bout of round(n / cycle) repetitions of
//!   the one-letter unit.
//!
//! A bout's unit is named by letters, as keywords are: one keyword's id, or for a cycle of
//! keywords and for a periodic run the id of the letter sequence (the cycle's rotation whose
//! letters sort first), so the same motion gets the same id wherever it repeats. The batch
//! pipeline ([`crate::offline::segment`]) and the live one (`src/online/pipeline.rs`) share the
//! tracker.

use serde::{Deserialize, Serialize};

use crate::config::BoutsConfig;
use crate::frame::FrameIndex;

/// What an event says: one occurrence of a keyword, or the start or end of a bout of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// One occurrence of a keyword.
    #[default]
    Occurrence,
    /// A bout's second repetition was decided: the span covers the first two.
    BoutStarted,
    /// A bout ended: the span covers every repetition, the count is final.
    BoutEnded,
}

impl EventKind {
    /// The payload's code: 0 occurrence, 1 bout started, 2 bout ended.
    pub fn code(self) -> u32 {
        match self {
            Self::Occurrence => 0,
            Self::BoutStarted => 1,
            Self::BoutEnded => 2,
        }
    }

    /// The kind of a payload code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Occurrence),
            1 => Some(Self::BoutStarted),
            2 => Some(Self::BoutEnded),
            _ => None,
        }
    }

    /// Whether it is the default (for `skip_serializing_if`).
    pub fn is_occurrence(&self) -> bool {
        *self == Self::Occurrence
    }
}

/// One repetition handed to a [`BoutTracker`]: a keyword occurrence.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Repetition {
    /// The keyword's id.
    pub unit: u32,
    /// Its letters.
    pub letters: Vec<u32>,
    /// First frame.
    pub start_frame: FrameIndex,
    /// One past the last frame.
    pub end_frame: FrameIndex,
}

impl Repetition {
    fn n_frames(&self) -> f64 {
        (self.end_frame - self.start_frame) as f64
    }
}

/// A bout: `count` repetitions of one unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bout {
    /// The unit's id (a keyword's, or that of a cycle's or a periodic run's letters).
    pub keyword: u32,
    /// The unit's letters (a cycle of keywords: their letters in the cycle's order).
    pub letters: Vec<u32>,
    /// Repetitions (complete cycles).
    pub count: u32,
    /// First frame of the first repetition.
    pub start_frame: FrameIndex,
    /// One past the last frame of the last repetition.
    pub end_frame: FrameIndex,
    /// Mean period, frames: from each repetition's start to the next one's (the last: to its
    /// end).
    pub period_frames: f64,
    /// Standard deviation of the periods, frames.
    pub period_spread_frames: f64,
}

/// The bout a [`BoutTracker`] has open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct OpenBout {
    /// The units of one cycle, in the order the bout repeats them.
    cycle: Vec<u32>,
    keyword: u32,
    letters: Vec<u32>,
    /// The place in the cycle of the next repetition.
    pos: usize,
    /// Complete cycles.
    count: u32,
    start_frame: FrameIndex,
    /// Start of the last complete cycle.
    cycle_start: FrameIndex,
    /// End of the last complete cycle.
    end_frame: FrameIndex,
    /// The first repetition (a late one may come before it).
    first: Repetition,
    /// The last repetition taken (perhaps of an incomplete cycle).
    last: Repetition,
    /// The repetitions of the incomplete cycle.
    pending: Vec<Repetition>,
    /// Sum and sum of squares of the start-to-start periods of complete cycles, frames.
    sum_period: f64,
    sum_period_sq: f64,
    /// Following the letters: the cycle's letters (empty: the bout follows occurrences).
    #[serde(default)]
    pattern: Vec<u32>,
    /// The place in `pattern` of the next letter.
    #[serde(default)]
    phase: usize,
    /// Letters matched, and start-to-start periods summed (following the letters).
    #[serde(default)]
    n_letters: u64,
    #[serde(default)]
    n_periods: u32,
    /// The place in `pattern` of a repetition's first letter (the bout's first letter's).
    #[serde(default)]
    rep_start: usize,
    /// Frames summed and letters taken at each place in `pattern`, after the first cycle.
    #[serde(default)]
    letter_frames: Vec<f64>,
    #[serde(default)]
    letter_count: Vec<u32>,
    /// Whether `cycle_start` is the start of a letter at `pattern`'s first place.
    #[serde(default)]
    cycle_started: bool,
    /// A letter outside the cycle just after the bout's last: a gap, if the next letter
    /// continues the cycle.
    #[serde(default)]
    gap: Option<(u32, FrameIndex, FrameIndex)>,
}

impl OpenBout {
    /// A bout of two cycles, `first` then `second` (the repetitions of each, in order), of the
    /// unit `keyword` named by `letters`.
    fn of_two(
        cycle: Vec<u32>,
        keyword: u32,
        letters: Vec<u32>,
        first: &[Repetition],
        second: &[Repetition],
    ) -> Self {
        let period = (second[0].start_frame - first[0].start_frame) as f64;
        let last = second[second.len() - 1].clone();
        Self {
            cycle,
            keyword,
            letters,
            pos: 0,
            count: 2,
            start_frame: first[0].start_frame,
            cycle_start: second[0].start_frame,
            end_frame: last.end_frame,
            first: first[0].clone(),
            last,
            pending: Vec::new(),
            sum_period: period,
            sum_period_sq: period * period,
            pattern: Vec::new(),
            phase: 0,
            n_letters: 0,
            n_periods: 0,
            rep_start: 0,
            letter_frames: Vec::new(),
            letter_count: Vec::new(),
            cycle_started: false,
            gap: None,
        }
    }

    /// Following the letters: the next letter `l` (symbol, first frame, one past the last).
    ///
    /// - A letter that continues the cycle is taken.
    /// - A gap between two bouts of one unit that the model labels as the unit's neighbouring
    ///   letter (the pose held) makes that letter last longer than in the bout's other cycles. A
    ///   letter at a repetition's boundary lasting longer than its mean in the bout by more than
    ///   `max_gap_ratio` times the mean cycle is a repetition and a gap too long to continue
    ///   the bout: a repetition's last letter is taken and ends the bout, its first ends it and
    ///   may begin the next. The means leave the bout's first cycle out: the letters at its
    ///   start are cut by it (a model that merges a unit's last and first letters reads one
    ///   letter where repetitions meet, twice as long as at the bout's start). Not checked with
    ///   `held` false.
    /// - One letter outside the cycle is a gap: the bout goes on when the letter after it
    ///   continues the cycle and the gap is at most `max_gap_ratio` times the mean cycle (as
    ///   between occurrences, [`follows`]); otherwise the bout ended before the gap.
    fn follow(&mut self, l: (u32, FrameIndex, FrameIndex), max_gap_ratio: f64, held: bool) -> Next {
        let m = self.pattern.len();
        if self.letter_count.len() != m {
            self.letter_frames = vec![0.0; m];
            self.letter_count = vec![0; m];
        }
        let cycle = self.letter_count.iter().all(|&n| n > 0).then(|| {
            (0..m)
                .map(|j| self.letter_frames[j] / f64::from(self.letter_count[j]))
                .sum::<f64>()
        });
        let continues = l.0 == self.pattern[self.phase];
        if let Some(gap) = self.gap.take() {
            let short = cycle.is_some_and(|c| (gap.2 - gap.1) as f64 <= max_gap_ratio * c);
            if !(short && continues) {
                return Next::Ended;
            }
        } else if !continues {
            self.gap = Some(l);
            return Next::Continues;
        }
        let i = self.phase;
        let frames = (l.2 - l.1) as f64;
        let long = held
            && cycle.is_some_and(|c| {
                let mean = self.letter_frames[i] / f64::from(self.letter_count[i]);
                frames - mean > max_gap_ratio * c
            });
        if long && i == self.rep_start {
            return Next::Ended;
        }
        if i == 0 {
            if self.cycle_started {
                let period = (l.1 - self.cycle_start) as f64;
                self.sum_period += period;
                self.sum_period_sq += period * period;
                self.n_periods += 1;
            }
            self.cycle_start = l.1;
            self.cycle_started = true;
        }
        if self.n_letters >= m as u64 {
            self.letter_frames[i] += frames;
            self.letter_count[i] += 1;
        }
        self.phase = (i + 1) % m;
        self.n_letters += 1;
        self.end_frame = l.2;
        if long && i == (self.rep_start + m - 1) % m {
            Next::EndsAfter
        } else {
            Next::Continues
        }
    }

    /// The bout as it stands: its complete cycles, the last one's own length as its period.
    fn bout(&self) -> Bout {
        if !self.pattern.is_empty() {
            // Following the letters: the cycles of which more than half the letters were seen
            // (letters / cycle rounded, a half down: a model that merges a unit's last and
            // first letters reads n repetitions of two letters as 2n + 1 letters).
            let m = self.pattern.len() as f64;
            let count = ((self.n_letters as f64 / m - 0.5).ceil() as u32).max(2);
            let mean = (self.end_frame - self.start_frame) as f64 / f64::from(count);
            let spread = if self.n_periods >= 2 {
                let n = f64::from(self.n_periods);
                let mu = self.sum_period / n;
                (self.sum_period_sq / n - mu * mu).max(0.0).sqrt()
            } else {
                0.0
            };
            return Bout {
                keyword: self.keyword,
                letters: self.letters.clone(),
                count,
                start_frame: self.start_frame,
                end_frame: self.end_frame,
                period_frames: mean,
                period_spread_frames: spread,
            };
        }
        let last = (self.end_frame - self.cycle_start) as f64;
        let n = f64::from(self.count);
        let mean = (self.sum_period + last) / n;
        let var = ((self.sum_period_sq + last * last) / n - mean * mean).max(0.0);
        Bout {
            keyword: self.keyword,
            letters: self.letters.clone(),
            count: self.count,
            start_frame: self.start_frame,
            end_frame: self.end_frame,
            period_frames: mean,
            period_spread_frames: var.sqrt(),
        }
    }
}

/// What a letter does to a bout that follows the letters ([`OpenBout::follow`]).
enum Next {
    /// The bout goes on (the letter continues it, or may be a gap within it).
    Continues,
    /// The letter continues the bout and ends it.
    EndsAfter,
    /// The bout ended before the letter (or before the gap before it).
    Ended,
}

/// The longest keyword a bout is looked for in the letters (the live payload's letter capacity).
const MAX_PATTERN_LETTERS: usize = 32;

/// Whether `b` follows `a` closely enough to repeat it: the gap between them is at most
/// `max_gap_ratio` times the mean of their durations.
fn follows(a: &Repetition, b: &Repetition, config: &BoutsConfig) -> bool {
    b.start_frame >= a.end_frame
        && ((b.start_frame - a.end_frame) as f64)
            <= config.max_gap_ratio * 0.5 * (a.n_frames() + b.n_frames())
}

/// The ids of units by their letters: a stream's keyword registry
/// ([`crate::chunk::StreamChunker`]), a batch corpus's keywords and bout units ([`UnitNames`]).
pub trait Names {
    /// The id registered for exactly these letters, if any.
    fn known(&self, letters: &[u32]) -> Option<u32>;
    /// The id of these letters, registered now if they have none (`None`: no id left).
    fn name(&mut self, letters: &[u32]) -> Option<u32>;
}

/// Names of a batch corpus: its keywords' ids, and after them the ids given to bout units that
/// are no keywords (in the order they are first named).
#[derive(Debug, Clone, Default)]
pub struct UnitNames {
    ids: std::collections::BTreeMap<Vec<u32>, u32>,
    next: u32,
    units: Vec<BoutUnit>,
}

impl UnitNames {
    /// The names of `keywords` (id, letters); a new unit gets the next id after `first_new - 1`.
    pub fn new(keywords: impl IntoIterator<Item = (u32, Vec<u32>)>, first_new: u32) -> Self {
        Self {
            ids: keywords.into_iter().map(|(id, l)| (l, id)).collect(),
            next: first_new,
            units: Vec::new(),
        }
    }

    /// The units named that are no keywords, in the order they were named.
    pub fn into_units(self) -> Vec<BoutUnit> {
        self.units
    }
}

impl Names for UnitNames {
    fn known(&self, letters: &[u32]) -> Option<u32> {
        self.ids.get(letters).copied()
    }

    fn name(&mut self, letters: &[u32]) -> Option<u32> {
        if let Some(id) = self.known(letters) {
            return Some(id);
        }
        let id = self.next;
        self.next += 1;
        self.ids.insert(letters.to_vec(), id);
        self.units.push(BoutUnit {
            id,
            letters: letters.to_vec(),
        });
        Some(id)
    }
}

/// Finds bouts in a sequence of keyword occurrences given in frame order, one at a time: the
/// same state machine for a batch corpus (per document) and a live stream (its state is part of
/// the stream's checkpoint).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BoutTracker {
    /// The latest consecutive repetitions not in a bout (at most 2 `max_cycle`).
    chain: Vec<Repetition>,
    open: Option<OpenBout>,
    /// End of the latest repetition taken: an occurrence that starts before it (reported late)
    /// is left out.
    last_end: FrameIndex,
    /// The latest letters ([`BoutTracker::push_letter`]): symbol, first frame, one past the last.
    #[serde(default)]
    letters: std::collections::VecDeque<(u32, FrameIndex, FrameIndex)>,
    /// The most letters kept (0: all).
    #[serde(default)]
    letter_capacity: usize,
    /// End of the latest bout ended: a bout following the letters begins after it.
    #[serde(default)]
    bout_end: FrameIndex,
}

impl BoutTracker {
    /// A tracker with nothing seen, that keeps every letter pushed to it.
    pub fn new() -> Self {
        Self::default()
    }

    /// A tracker that keeps the latest `letter_capacity` letters (a live stream's).
    pub fn with_letter_capacity(letter_capacity: usize) -> Self {
        Self {
            letter_capacity,
            ..Self::default()
        }
    }

    /// Takes the next letter of the stream or document (symbol, first frame, one past the last;
    /// in order, before the occurrences that cover it are pushed): an open bout that follows its
    /// letters grows by it, or ends when it breaks the cycle; otherwise the newest letters may
    /// open a bout. `min_period`: the shortest cycle, frames, of a cycle no name is known for.
    pub fn push_letter(
        &mut self,
        letter: (u32, FrameIndex, FrameIndex),
        names: &mut dyn Names,
        config: &BoutsConfig,
        min_period: FrameIndex,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        self.letters.push_back(letter);
        if self.letter_capacity > 0 && self.letters.len() > self.letter_capacity {
            self.letters.pop_front();
        }
        let Some(open) = &mut self.open else {
            self.detect_in_letters(names, config, min_period, out);
            return;
        };
        if open.pattern.is_empty() || letter.1 < open.end_frame {
            return;
        }
        match open.follow(letter, config.max_gap_ratio, true) {
            Next::Continues => self.last_end = self.last_end.max(open.end_frame),
            Next::EndsAfter => self.end_open(out),
            Next::Ended => {
                self.end_open(out);
                // The letters after the bout may already be two cycles of another.
                self.detect_in_letters(names, config, min_period, out);
            }
        }
    }

    /// Opens a bout when the newest letters are one cycle of letters twice over, from any of
    /// its letters on: a repetition is seen in the letters before the chunker decides its word
    /// (or before any word of it is a keyword). The cycle is named by [`Self::name_cycle`].
    fn detect_in_letters(
        &mut self,
        names: &mut dyn Names,
        config: &BoutsConfig,
        min_period: FrameIndex,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        let n = self.letters.len();
        if self.letters.back().is_some_and(|l| l.2 <= self.last_end) {
            return;
        }
        for m in 2..=(n / 2).min(MAX_PATTERN_LETTERS) {
            let (a, b) = (n - 2 * m, n - m);
            if !(0..m).all(|i| self.letters[a + i].0 == self.letters[b + i].0)
                || self.letters[a].1 < self.last_end
            {
                continue;
            }
            // Two letters in turn is also how a model flickers between two poses: such a cycle
            // needs a third repetition before it, named or not.
            if m == 2
                && !(a >= 2
                    && self.letters[a - 2].0 == self.letters[a].0
                    && self.letters[a - 1].0 == self.letters[a + 1].0
                    && self.letters[a - 2].1 >= self.last_end)
            {
                continue;
            }
            let pattern: Vec<u32> = (b..n).map(|j| self.letters[j].0).collect();
            if repeated_root(&pattern).is_some() {
                continue;
            }
            let Some((keyword, letters)) = self.name_cycle(&pattern, a, names, min_period) else {
                continue;
            };
            let rep = |i: usize| Repetition {
                unit: keyword,
                letters: letters.clone(),
                start_frame: self.letters[i].1,
                end_frame: self.letters[i + m - 1].2,
            };
            let (first, second) = (rep(a), rep(b));
            let open = OpenBout::of_two(vec![keyword], keyword, letters, &[first], &[second]);
            self.open_bout(open, pattern, config.max_gap_ratio, out);
            return;
        }
    }

    /// The unit that `pattern`, the newest letters, repeats (its two cycles begin at letter
    /// `a`), as its id and letters. A cycle has no phase of its own: the model may register a
    /// unit performed as "0 8 12 ..." as "8 12 0". So, in order:
    /// - of its rotations with a name, the one named first (the smallest id): the same
    ///   motion keeps its name whichever rotation became a keyword later;
    /// - else a rotation a named word repeats (a keyword "8 17 8 17" names "8 17"), named as
    ///   that word's occurrences are split into repetitions;
    /// - else, when no named word is part of it and its newest two cycles (three for a cycle of
    ///   two letters) are a plausible repetition (their letters back to back, each cycle at
    ///   least `min_period` frames, none more than twice another, as the keywords' stable
    ///   durations allow), a new name for its rotation that sorts first: a unit repeated
    ///   before any word of it is a keyword.
    fn name_cycle(
        &self,
        pattern: &[u32],
        a: usize,
        names: &mut dyn Names,
        min_period: FrameIndex,
    ) -> Option<(u32, Vec<u32>)> {
        let m = pattern.len();
        let rotations: Vec<Vec<u32>> = (0..m)
            .map(|r| pattern[r..].iter().chain(&pattern[..r]).copied().collect())
            .collect();
        let first_named = |form: &dyn Fn(&[u32]) -> Vec<u32>| {
            rotations
                .iter()
                .filter_map(|r| names.known(&form(r)).map(|id| (id, r)))
                .min_by_key(|(id, _)| *id)
                .map(|(id, r)| (id, r.clone()))
        };
        if let Some(named) = first_named(&|r| r.to_vec()) {
            return Some(named);
        }
        for k in 2..=MAX_PATTERN_LETTERS / m {
            if let Some((_, r)) = first_named(&|r| r.repeat(k)) {
                return names.name(&r).map(|id| (id, r));
            }
        }
        // A cycle that holds a named word is that word with other letters between its
        // repetitions: its bouts are the word's, their gaps judged as between occurrences.
        let holds_named = (2..m).any(|len| {
            (0..m).any(|at| {
                let part: Vec<u32> = (0..len).map(|i| pattern[(at + i) % m]).collect();
                names.known(&part).is_some()
            })
        });
        if holds_named {
            return None;
        }
        // (A cycle of two letters has a third repetition before these two: `detect_in_letters`
        // checked its letters.)
        let n_cycles = if m == 2 { 3 } else { 2 };
        let l = &self.letters;
        let from = (a + 2 * m).checked_sub(n_cycles * m)?;
        let cycles: Vec<FrameIndex> = (0..n_cycles)
            .map(|c| l[from + c * m + m - 1].2 - l[from + c * m].1)
            .collect();
        let (shortest, longest) = (cycles.iter().min()?, cycles.iter().max()?);
        let back_to_back = (from..a + 2 * m - 1).all(|i| l[i].2 == l[i + 1].1);
        if !back_to_back || *shortest < min_period.max(1) || *longest > 2 * shortest {
            return None;
        }
        let r = rotations.into_iter().min()?;
        names.name(&r).map(|id| (id, r))
    }

    /// Opens `open` (its `bout_started`, spanning its first two cycles), following the letters
    /// of `pattern` when they are at hand, and ends it at once if they already break it.
    fn open_bout(
        &mut self,
        mut open: OpenBout,
        pattern: Vec<u32>,
        max_gap_ratio: f64,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        let started = open.bout();
        let broken = self.follow_letters(&mut open, pattern, max_gap_ratio);
        out.push((EventKind::BoutStarted, started));
        self.open = Some(open);
        self.chain.clear();
        if broken {
            self.end_open(out);
        }
    }

    /// Ends the open bout: its `bout_ended`; occurrences within it are not taken again, and
    /// the next bout does not reach back into it.
    fn end_open(&mut self, out: &mut Vec<(EventKind, Bout)>) {
        if let Some(open) = self.open.take() {
            self.last_end = self.last_end.max(open.end_frame);
            self.bout_end = self.bout_end.max(open.end_frame);
            out.push((EventKind::BoutEnded, open.bout()));
            self.chain.clear();
        }
    }

    /// Has a bout just opened follow its letters when they are at hand: from the first place its
    /// cycle's letters appear in full within its first repetition, back over the letters before
    /// it that continue the cycle (back to back, after the previous bout), then forward over
    /// those after; it ends at once if a letter already breaks the cycle. `false`: the letters
    /// are not at hand (the bout follows the occurrences), or they continue it.
    fn follow_letters(
        &mut self,
        open: &mut OpenBout,
        pattern: Vec<u32>,
        max_gap_ratio: f64,
    ) -> bool {
        let (buf, m) = (&self.letters, pattern.len());
        if m == 0 {
            return false;
        }
        // The letters are in frame order: the bout's start is found by bisection.
        let from = buf.partition_point(|l| l.1 < open.start_frame);
        let Some(j0) = (from..buf.len().saturating_sub(m - 1))
            .find(|&j| (0..m).all(|i| buf[j + i].0 == pattern[i]))
        else {
            return false;
        };
        if buf[j0].1 >= open.first.end_frame {
            return false;
        }
        let place = |j: usize| (j as i64 - j0 as i64).rem_euclid(m as i64) as usize;
        let mut jb = j0;
        while jb > 0
            && buf[jb - 1].0 == pattern[place(jb - 1)]
            && buf[jb - 1].2 == buf[jb].1
            && buf[jb - 1].1 >= self.bout_end
        {
            jb -= 1;
        }
        // From letter jb on, one at a time, as they came (none is taken as held: they made the
        // two cycles that opened the bout, or continue them).
        open.pattern = pattern;
        open.rep_start = place(jb);
        open.phase = open.rep_start;
        open.start_frame = buf[jb].1;
        (open.n_letters, open.n_periods, open.cycle_started) = (0, 0, false);
        (open.sum_period, open.sum_period_sq) = (0.0, 0.0);
        open.letter_count.clear();
        open.gap = None;
        let mut broken = false;
        for &l in buf.range(jb..) {
            if !matches!(open.follow(l, max_gap_ratio, false), Next::Continues) {
                broken = true;
                break;
            }
        }
        if !open.cycle_started {
            open.cycle_start = open.start_frame;
        }
        self.last_end = self.last_end.max(open.end_frame);
        broken
    }

    /// Takes a keyword occurrence ([`BoutTracker::push`]); one whose letters are a shorter word
    /// repeated k times goes in as its k repetitions, split where `letter_spans` (the frames of
    /// each of its letters, asked for only then) says, or whole when they are not known.
    /// `names` names the shorter word (`None`: no id left; the occurrence is left out).
    pub fn push_occurrence(
        &mut self,
        word: &super::Occurrence,
        letter_spans: impl FnOnce() -> Option<Vec<(FrameIndex, FrameIndex)>>,
        config: &BoutsConfig,
        names: &mut dyn Names,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        let root = repeated_root(&word.letters);
        let spans = root.and_then(|_| letter_spans());
        if let (Some((p, k)), Some(spans)) = (root, spans) {
            let Some(unit) = names.name(&word.letters[..p]) else {
                return;
            };
            for i in 0..k {
                let rep = Repetition {
                    unit,
                    letters: word.letters[..p].to_vec(),
                    start_frame: spans[i * p].0,
                    end_frame: spans[(i + 1) * p - 1].1,
                };
                self.push(rep, config, names, out);
            }
            return;
        }
        let rep = Repetition {
            unit: word.keyword,
            letters: word.letters.clone(),
            start_frame: word.start_frame,
            end_frame: word.end_frame,
        };
        self.push(rep, config, names, out);
    }

    /// Takes the next occurrence (frames after the previous one's; an earlier one is ignored)
    /// and appends the bout events it decides. `names` names a cycle of keywords by its
    /// letters (`None`: no id left; the cycle is not reported).
    pub fn push(
        &mut self,
        rep: Repetition,
        config: &BoutsConfig,
        names: &mut dyn Names,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        if rep.end_frame <= rep.start_frame {
            return;
        }
        if rep.start_frame < self.last_end {
            // Reported late (the chunker changed its mind): it can only extend an open bout of
            // one keyword at its start.
            if let Some(open) = &mut self.open
                && open.pattern.is_empty()
                && open.cycle.len() == 1
                && open.cycle[0] == rep.unit
                && follows(&rep, &open.first, config)
            {
                let period = (open.start_frame - rep.start_frame) as f64;
                open.sum_period += period;
                open.sum_period_sq += period * period;
                open.start_frame = rep.start_frame;
                open.count += 1;
                open.first = rep;
            }
            return;
        }
        self.last_end = rep.end_frame;
        if self.open.as_ref().is_some_and(|o| !o.pattern.is_empty()) {
            // The bout follows the letters, which came first.
            return;
        }
        if let Some(open) = &mut self.open {
            if open.cycle[open.pos] == rep.unit && follows(&open.last, &rep, config) {
                open.pending.push(rep.clone());
                open.last = rep;
                open.pos += 1;
                if open.pos == open.cycle.len() {
                    let start = open.pending[0].start_frame;
                    let period = (start - open.cycle_start) as f64;
                    open.sum_period += period;
                    open.sum_period_sq += period * period;
                    open.cycle_start = start;
                    open.end_frame = open.last.end_frame;
                    open.count += 1;
                    open.pos = 0;
                    open.pending.clear();
                }
                return;
            }
            let open = self.open.take().expect("a bout is open");
            out.push((EventKind::BoutEnded, open.bout()));
            // The incomplete cycle's repetitions may begin the next bout.
            self.chain = open.pending;
        }
        if self
            .chain
            .last()
            .is_some_and(|last| !follows(last, &rep, config))
        {
            self.chain.clear();
        }
        self.chain.push(rep);
        let keep = 2 * config.max_cycle;
        if self.chain.len() > keep {
            self.chain.drain(..self.chain.len() - keep);
        }
        self.detect(config, names, out);
    }

    /// Opens a bout when the chain ends with two repetitions of a cycle of at most `max_cycle`
    /// keywords (the shortest such cycle).
    fn detect(
        &mut self,
        config: &BoutsConfig,
        names: &mut dyn Names,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        let n = self.chain.len();
        for c in 1..=config.max_cycle {
            if n < 2 * c {
                break;
            }
            let (first, second) = (&self.chain[n - 2 * c..n - c], &self.chain[n - c..]);
            if !first.iter().zip(second).all(|(a, b)| a.unit == b.unit) {
                continue;
            }
            let units: Vec<u32> = second.iter().map(|r| r.unit).collect();
            if repeated_root(&units).is_some() {
                continue;
            }
            let (keyword, letters) = if c == 1 {
                (second[0].unit, first[0].letters.clone())
            } else {
                let letters = cycle_letters(second);
                match names.name(&letters) {
                    Some(id) => (id, letters),
                    None => continue,
                }
            };
            // The cycle's letters: the shortest form of each keyword in it (without a letter of
            // context), in the bout's order.
            let pattern: Vec<u32> = first
                .iter()
                .zip(second)
                .flat_map(|(a, b)| {
                    if a.letters.len() <= b.letters.len() {
                        &a.letters
                    } else {
                        &b.letters
                    }
                    .iter()
                    .copied()
                })
                .collect();
            let open = OpenBout::of_two(units, keyword, letters, first, second);
            self.open_bout(open, pattern, config.max_gap_ratio, out);
            return;
        }
    }

    /// The decided frames reach `horizon` with no further occurrence: a bout ends once a next
    /// repetition that follows its last (within the gap allowed) and lasts up to twice as long
    /// (the keywords' r_τ = 0.5) would have been decided.
    pub fn idle(
        &mut self,
        horizon: FrameIndex,
        config: &BoutsConfig,
        out: &mut Vec<(EventKind, Bout)>,
    ) {
        let Some(open) = self.open.as_ref().filter(|o| o.pattern.is_empty()) else {
            return;
        };
        let last = &open.last;
        let allowed = (config.max_gap_ratio + 2.0) * last.n_frames();
        if horizon > last.end_frame && (horizon - last.end_frame) as f64 > allowed {
            self.end_open(out);
        }
    }

    /// The stream or document ends: an open bout ends.
    pub fn finish(&mut self, out: &mut Vec<(EventKind, Bout)>) {
        self.end_open(out);
        self.chain.clear();
        self.letters.clear();
        self.last_end = 0;
        self.bout_end = 0;
    }
}

/// The letters of a cycle of repetitions, from the rotation whose letters sort first (so the
/// same cycle gets the same name whichever keyword a bout of it began with).
fn cycle_letters(cycle: &[Repetition]) -> Vec<u32> {
    (0..cycle.len())
        .map(|s| {
            (0..cycle.len())
                .flat_map(|i| cycle[(s + i) % cycle.len()].letters.iter().copied())
                .collect::<Vec<u32>>()
        })
        .min()
        .expect("a cycle has repetitions")
}

/// `(p, k)` when `seq` is its first `p` items repeated `k` >= 2 times (the shortest such `p`);
/// `None` when it is no repetition.
pub fn repeated_root<T: PartialEq>(seq: &[T]) -> Option<(usize, usize)> {
    let n = seq.len();
    (1..n)
        .filter(|&p| n.is_multiple_of(p))
        .find(|&p| (p..n).all(|i| seq[i] == seq[i - p]))
        .map(|p| (p, n / p))
}

/// The cycle of a letter's run, in frames: `frames` is the run (row-major, `n_dims` values per
/// frame). Each frame is centred on the run's mean; r(P) is the correlation of frames t and t +
/// P over the run. The cycle is the first P >= `min_period` at which r has dipped below 0 and
/// has a peak of at least `min_r` and of three times chance (3 / sqrt(values overlapping)), in
/// frames between lags from the parabola through the peak and its neighbours; `None` when there
/// is none of at most 2n/3 frames (so that round(n / cycle) >= 2).
pub fn run_cycle(frames: &[f64], n_dims: usize, min_period: usize, min_r: f64) -> Option<f64> {
    let n = frames.len() / n_dims.max(1);
    let min_period = min_period.max(2);
    if n_dims == 0 || n < 2 * min_period {
        return None;
    }
    let mut mean = vec![0.0; n_dims];
    for x in frames.chunks_exact(n_dims) {
        for (m, v) in mean.iter_mut().zip(x) {
            *m += v;
        }
    }
    for m in &mut mean {
        *m /= n as f64;
    }
    let centred: Vec<f64> = frames
        .chunks_exact(n_dims)
        .flat_map(|x| x.iter().zip(&mean).map(|(v, m)| v - m))
        .collect();
    let norm: Vec<f64> = centred
        .chunks_exact(n_dims)
        .map(|x| x.iter().map(|v| v * v).sum())
        .collect();
    // Prefix sums of the squared norms: the energies of the two overlapping stretches.
    let mut prefix = vec![0.0; n + 1];
    for t in 0..n {
        prefix[t + 1] = prefix[t] + norm[t];
    }
    let r = |p: usize| -> f64 {
        let dot: f64 = (0..n - p)
            .map(|t| {
                let (a, b) = (
                    &centred[t * n_dims..][..n_dims],
                    &centred[(t + p) * n_dims..][..n_dims],
                );
                a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>()
            })
            .sum();
        let e = (prefix[n - p] * (prefix[n] - prefix[p])).sqrt();
        if e > 0.0 { dot / e } else { 0.0 }
    };
    // A cycle of up to 2n/3 frames: round(n / cycle) is then 2 or more.
    let max_p = 2 * n / 3;
    let rs: Vec<f64> = (0..=max_p)
        .map(|p| if p == 0 { 1.0 } else { r(p) })
        .collect();
    let mut dipped = false;
    for p in 1..=max_p {
        dipped |= rs[p] < 0.0;
        let peak = rs[p] >= rs[p - 1] && rs.get(p + 1).is_none_or(|&next| rs[p] >= next);
        // Above chance too: white noise gives r(P) a standard deviation of about 1 /
        // sqrt(values overlapping).
        let chance = 3.0 / ((n_dims * (n - p)) as f64).sqrt();
        if dipped && p >= min_period && rs[p] >= min_r.max(chance) && peak {
            // The peak between lags, from the parabola through its neighbours.
            let Some(&next) = rs.get(p + 1) else {
                return Some(p as f64);
            };
            let curve = rs[p - 1] - 2.0 * rs[p] + next;
            let shift = if curve < 0.0 {
                (0.5 * (rs[p - 1] - next) / curve).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            return Some(p as f64 + shift);
        }
    }
    None
}

/// The repetitions of a periodic run of `n_frames` frames with cycle `period`: round(n /
/// period), at least 2.
pub fn run_count(n_frames: usize, period: f64) -> u32 {
    ((n_frames as f64 / period).round() as u32).max(2)
}

/// The bout of a periodic run of `symbol` over frames [start, end) with `count` cycles, its
/// period their mean length (the cycles' spread is not measured: 0).
pub fn periodic_run_bout(
    keyword: u32,
    symbol: u32,
    start: FrameIndex,
    end: FrameIndex,
    count: u32,
) -> Bout {
    Bout {
        keyword,
        letters: vec![symbol],
        count,
        start_frame: start,
        end_frame: end,
        period_frames: (end - start) as f64 / f64::from(count),
        period_spread_frames: 0.0,
    }
}

/// A bout in a batch corpus, as the segment JSON has it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DocBout {
    /// The document (recording).
    pub doc: usize,
    /// The bout.
    #[serde(flatten)]
    pub bout: Bout,
    /// `start_frame` in seconds.
    pub start_s: f64,
    /// `end_frame` in seconds.
    pub end_s: f64,
    /// The mean period, seconds.
    pub period_s: f64,
    /// The standard deviation of the periods, seconds.
    pub period_spread_s: f64,
    /// Found within one letter's run ([`run_cycle`]) rather than from repeated keywords.
    pub periodic_run: bool,
}

/// A bout's unit that is no keyword of the corpus (a cycle of keywords, a periodic run's
/// letter), with the id it is given after the keywords'.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BoutUnit {
    /// Its id (after every keyword's).
    pub id: u32,
    /// Its letters.
    pub letters: Vec<u32>,
}

/// The bouts of a batch corpus.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct CorpusBouts {
    /// Every bout (as it ended), by document, then start.
    pub bouts: Vec<DocBout>,
    /// The bouts' units that are no keywords.
    #[serde(rename = "bout_units")]
    pub units: Vec<BoutUnit>,
    /// Every bout event (a start, then its end), by document then frame, with its
    /// document: what `segment --events-out` writes.
    #[serde(skip)]
    pub events: Vec<(usize, EventKind, Bout)>,
}

/// The bouts of a chunked corpus: per document, its keywords' occurrences in frame order
/// through a [`BoutTracker`] (a word that is a shorter one repeated split into its
/// repetitions), and, with `periodic_runs`, each letter's run of at least `min_run_s` seconds
/// with a cycle ([`run_cycle`]) over its frames (`frames[d]`: document d's frames, row-major,
/// `n_dims` values each).
pub fn corpus_bouts(
    docs: &[super::Document],
    keywords: &[super::Keyword],
    frames: &[&[f64]],
    n_dims: usize,
    config: &BoutsConfig,
    frame_rate_hz: f64,
) -> CorpusBouts {
    let mut names = UnitNames::new(
        keywords.iter().map(|k| (k.id, k.letters.clone())),
        keywords.len() as u32,
    );
    let min_period = (config.min_period_s * frame_rate_hz).ceil() as FrameIndex;
    let mut events: Vec<(usize, EventKind, Bout, bool)> = Vec::new();
    for (d, doc) in docs.iter().enumerate() {
        let mut occ: Vec<&super::DocOccurrence> = keywords
            .iter()
            .flat_map(|k| &k.occurrences)
            .filter(|o| o.doc == d)
            .collect();
        occ.sort_by_key(|o| o.word.start_frame);
        let mut tracker = BoutTracker::new();
        let mut out = Vec::new();
        // The letters first, as a stream settles them before it decides their words.
        for l in &doc.letters {
            let letter = (l.symbol, l.start_frame, l.end_frame);
            tracker.push_letter(letter, &mut names, config, min_period, &mut out);
        }
        for o in occ {
            let first = o.word.start_letter as usize;
            let spans = || {
                let letters = doc.letters.get(first..first + o.word.letters.len())?;
                Some(
                    letters
                        .iter()
                        .map(|l| (l.start_frame, l.end_frame))
                        .collect(),
                )
            };
            tracker.push_occurrence(&o.word, spans, config, &mut names, &mut out);
        }
        tracker.finish(&mut out);
        events.extend(out.into_iter().map(|(kind, b)| (d, kind, b, false)));
        if !config.periodic_runs {
            continue;
        }
        let min_run = (config.min_run_s * frame_rate_hz).ceil() as u64;
        for l in &doc.letters {
            let n = l.end_frame - l.start_frame;
            if n < min_run.max(1) {
                continue;
            }
            let (a, b) = (
                l.start_frame as usize * n_dims,
                l.end_frame as usize * n_dims,
            );
            let Some(period) = frames.get(d).and_then(|f| f.get(a..b)).and_then(|run| {
                run_cycle(run, n_dims, min_period as usize, config.min_autocorrelation)
            }) else {
                continue;
            };
            let Some(keyword) = names.name(&[l.symbol]) else {
                continue;
            };
            let count = run_count(n as usize, period);
            let bout = periodic_run_bout(keyword, l.symbol, l.start_frame, l.end_frame, count);
            let started = Bout {
                count: 2,
                end_frame: (l.start_frame + (2.0 * period).round() as u64).min(l.end_frame),
                ..bout.clone()
            };
            events.push((d, EventKind::BoutStarted, started, true));
            events.push((d, EventKind::BoutEnded, bout, true));
        }
    }
    events.sort_by_key(|(d, kind, b, _)| {
        let at = if *kind == EventKind::BoutStarted {
            b.start_frame
        } else {
            b.end_frame
        };
        (*d, at, kind.code())
    });
    let s = |f: f64| f / frame_rate_hz;
    let mut bouts: Vec<DocBout> = events
        .iter()
        .filter(|(_, kind, _, _)| *kind == EventKind::BoutEnded)
        .map(|(d, _, b, periodic)| DocBout {
            doc: *d,
            start_s: s(b.start_frame as f64),
            end_s: s(b.end_frame as f64),
            period_s: s(b.period_frames),
            period_spread_s: s(b.period_spread_frames),
            periodic_run: *periodic,
            bout: b.clone(),
        })
        .collect();
    bouts.sort_by_key(|b| (b.doc, b.bout.start_frame, b.periodic_run));
    CorpusBouts {
        bouts,
        units: names.into_units(),
        events: events.into_iter().map(|(d, k, b, _)| (d, k, b)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rep(unit: u32, start: FrameIndex, end: FrameIndex) -> Repetition {
        Repetition {
            unit,
            letters: vec![unit * 10, unit * 10 + 1],
            start_frame: start,
            end_frame: end,
        }
    }

    /// Feeds occurrences (unit, start, end) and ends the sequence.
    fn run(reps: &[(u32, FrameIndex, FrameIndex)]) -> Vec<(EventKind, Bout)> {
        let config = BoutsConfig::default();
        let mut t = BoutTracker::new();
        let mut out = Vec::new();
        let mut names = UnitNames::new([], 100);
        for &(u, s, e) in reps {
            t.push(rep(u, s, e), &config, &mut names, &mut out);
        }
        t.finish(&mut out);
        out
    }

    #[test]
    fn consecutive_occurrences_of_one_keyword_are_one_bout_with_their_count_and_period() {
        // Four repetitions of 10 frames with gaps of 0-2 frames (at most a quarter of a
        // repetition), then another keyword once, then unit 1 twice after a long pause.
        let out = run(&[
            (1, 0, 10),
            (1, 12, 22),
            (1, 22, 32),
            (1, 34, 44),
            (2, 44, 60),
            (1, 200, 210),
            (1, 210, 220),
        ]);
        let kinds: Vec<EventKind> = out.iter().map(|(k, _)| *k).collect();
        use EventKind::*;
        assert_eq!(kinds, [BoutStarted, BoutEnded, BoutStarted, BoutEnded]);
        let started = &out[0].1;
        assert_eq!(
            (started.count, started.start_frame, started.end_frame),
            (2, 0, 22)
        );
        let ended = &out[1].1;
        assert_eq!(
            (
                ended.keyword,
                ended.count,
                ended.start_frame,
                ended.end_frame
            ),
            (1, 4, 0, 44)
        );
        // Periods 12, 10, 12 and the last repetition's 10.
        assert!((ended.period_frames - 11.0).abs() < 1e-12);
        assert!((ended.period_spread_frames - 1.0).abs() < 1e-12);
        assert_eq!((out[3].1.count, out[3].1.start_frame), (2, 200));
    }

    #[test]
    fn a_gap_longer_than_the_ratio_allows_splits_a_bout() {
        // Gap 3 > 0.25 x 10: no bout from the first two; the next three make one.
        let out = run(&[(1, 0, 10), (1, 13, 23), (1, 23, 33), (1, 33, 43)]);
        assert_eq!(out.len(), 2);
        assert_eq!((out[1].1.count, out[1].1.start_frame), (3, 13));
    }

    #[test]
    fn a_cycle_of_two_keywords_is_a_bout_named_by_its_rotation_whose_letters_sort_first() {
        // B A B A B A B: three complete cycles of (B A) and a trailing B.
        let reps: Vec<(u32, FrameIndex, FrameIndex)> = (0..7)
            .map(|i| (if i % 2 == 0 { 2 } else { 1 }, i * 10, i * 10 + 10))
            .collect();
        let out = run(&reps);
        assert_eq!(out.len(), 2);
        let b = &out[1].1;
        assert_eq!((b.count, b.start_frame, b.end_frame), (3, 0, 60));
        // Unit 1's letters [10, 11] sort before unit 2's [20, 21].
        assert_eq!(b.letters, [10, 11, 20, 21]);
        assert_eq!(b.keyword, 100);
        // The same cycle begun with A gets the same name.
        let out = run(&[(1, 0, 10), (2, 10, 20), (1, 20, 30), (2, 30, 40)]);
        assert_eq!((out[1].1.keyword, out[1].1.count), (100, 2));
    }

    #[test]
    fn a_bout_ends_when_the_decided_frames_pass_its_last_repetition_by_more_than_the_gap() {
        let config = BoutsConfig::default();
        let mut t = BoutTracker::new();
        let mut out = Vec::new();
        let mut names = UnitNames::default();
        for (s, e) in [(0, 10), (10, 20), (20, 30)] {
            t.push(rep(1, s, e), &config, &mut names, &mut out);
        }
        t.idle(52, &config, &mut out);
        assert_eq!(
            out.len(),
            1,
            "a next repetition of 20 frames may still be undecided"
        );
        t.idle(53, &config, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!((out[1].0, out[1].1.count), (EventKind::BoutEnded, 3));
        // A late occurrence inside what was already taken is left out.
        t.push(rep(1, 15, 25), &config, &mut names, &mut out);
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn a_bout_opens_on_a_keyword_spelt_twice_in_the_letters_and_follows_them_to_the_break() {
        // Letters of 10 frames: 9, then [1 2 3] four times, then 7 and 8.
        let symbols: Vec<u32> = std::iter::once(9)
            .chain([1, 2, 3].repeat(4))
            .chain([7, 8])
            .collect();
        let mut names = UnitNames::new([(5, vec![1, 2, 3])], 100);
        let config = BoutsConfig::default();
        let mut t = BoutTracker::new();
        let mut out = Vec::new();
        for (i, &s) in symbols.iter().enumerate() {
            let at = 10 * i as FrameIndex;
            t.push_letter((s, at, at + 10), &mut names, &config, 1, &mut out);
            if i == 6 {
                // The second [1 2 3] just settled: the bout started, spanning the first two.
                assert_eq!(out.len(), 1);
                assert_eq!(
                    (out[0].0, out[0].1.count, out[0].1.start_frame),
                    (EventKind::BoutStarted, 2, 10)
                );
            }
        }
        // The 7 could have been a gap within the bout; the 8 after it broke the cycle: four
        // repetitions over frames 10-130, one every 30 frames.
        assert_eq!(out.len(), 2);
        let b = &out[1].1;
        assert_eq!(
            (out[1].0, b.keyword, b.count, b.start_frame, b.end_frame),
            (EventKind::BoutEnded, 5, 4, 10, 130)
        );
        assert!((b.period_frames - 30.0).abs() < 1e-12 && b.period_spread_frames < 1e-12);
        // The same letters from another phase ([2 3 1] twice) open a bout of the same keyword.
        let mut t2 = BoutTracker::new();
        let mut out2 = Vec::new();
        for (i, &s) in [9, 2, 3, 1, 2, 3, 1, 7, 8].iter().enumerate() {
            let at = 10 * i as FrameIndex;
            t2.push_letter((s, at, at + 10), &mut names, &config, 1, &mut out2);
        }
        let b2 = &out2[1].1;
        assert_eq!(
            (
                b2.keyword,
                b2.letters.as_slice(),
                b2.count,
                b2.start_frame,
                b2.end_frame
            ),
            (5, &[1, 2, 3][..], 2, 10, 70)
        );
        // Occurrences the chunker decides later within the bout add nothing.
        let mut names = UnitNames::default();
        for k in 0..4 {
            t.push(
                rep(5, 10 + 30 * k, 40 + 30 * k),
                &config,
                &mut names,
                &mut out,
            );
        }
        assert_eq!(out.len(), 2);
    }

    /// Feeds letters (symbol, frames) back to back from frame 0 with `names`, then ends.
    fn letters(
        seq: &[(u32, FrameIndex)],
        names: &mut UnitNames,
        min_period: FrameIndex,
    ) -> Vec<(EventKind, Bout)> {
        let config = BoutsConfig::default();
        let mut t = BoutTracker::new();
        let mut out = Vec::new();
        let mut at = 0;
        for &(symbol, n) in seq {
            t.push_letter((symbol, at, at + n), names, &config, min_period, &mut out);
            at += n;
        }
        t.finish(&mut out);
        out
    }

    /// The (count, first frame, one past the last) of each bout ended.
    fn ended(out: &[(EventKind, Bout)]) -> Vec<(u32, FrameIndex, FrameIndex)> {
        out.iter()
            .filter(|(k, _)| *k == EventKind::BoutEnded)
            .map(|(_, b)| (b.count, b.start_frame, b.end_frame))
            .collect()
    }

    #[test]
    fn a_cycle_no_keyword_names_is_a_bout_when_its_cycles_are_a_plausible_repetition() {
        // 9, then [2 3 1] three times (cycles of 30 frames), then 7: no name is known.
        let seq: Vec<(u32, FrameIndex)> = std::iter::once((9, 10))
            .chain([(2, 10), (3, 10), (1, 10)].repeat(3))
            .chain(std::iter::once((7, 10)))
            .collect();
        let mut names = UnitNames::new([], 100);
        let out = letters(&seq, &mut names, 30);
        assert_eq!(ended(&out), [(3, 10, 100)]);
        // Named by the rotation that sorts first, registered as a new unit.
        assert_eq!(
            (out[1].1.keyword, out[1].1.letters.as_slice()),
            (100, &[1, 2, 3][..])
        );
        assert_eq!(names.clone().into_units().len(), 1);
        // Once named, the same cycle in another phase gets the same id.
        let other = [[(3, 10), (1, 10), (2, 10)]; 2].concat();
        assert_eq!(letters(&other, &mut names, 30)[1].1.keyword, 100);
        // Cycles shorter than the shortest period, or one more than twice the other: no bout.
        assert!(letters(&seq, &mut UnitNames::new([], 100), 31).is_empty());
        let uneven = [(2, 10), (3, 10), (1, 10), (2, 40), (3, 10), (1, 11)];
        assert!(letters(&uneven, &mut UnitNames::new([], 100), 5).is_empty());
        let even = [(2, 10), (3, 10), (1, 10), (2, 40), (3, 10), (1, 10)];
        assert_eq!(
            ended(&letters(&even, &mut UnitNames::new([], 100), 5)).len(),
            1
        );
        // Two letters in turn need three cycles, named or not (a model flickers so between
        // two poses).
        let two = |k: usize| [[(2, 10), (1, 10)]; 3][..k].concat();
        assert!(letters(&two(2), &mut UnitNames::new([], 100), 5).is_empty());
        assert!(letters(&two(2), &mut UnitNames::new([(5, vec![1, 2])], 100), 5).is_empty());
        assert_eq!(
            ended(&letters(&two(3), &mut UnitNames::new([], 100), 5)),
            [(3, 0, 60)]
        );
        // A keyword with another letter between its repetitions, [1 2 3] 9 [1 2 3] 9: no cycle
        // of its own (the gaps, a third of the keyword, are too long for a bout of it).
        let spaced = [[(1, 10), (2, 10), (3, 10), (9, 10)]; 2].concat();
        assert_eq!(letters(&spaced, &mut UnitNames::new([], 100), 5).len(), 2);
        let named = &mut UnitNames::new([(5, vec![1, 2, 3])], 100);
        assert!(letters(&spaced, named, 5).is_empty());
    }

    #[test]
    fn a_cycle_is_named_first_by_its_oldest_rotation_then_by_a_word_that_repeats_it() {
        let seq = [
            (9, 10),
            (2, 10),
            (1, 10),
            (2, 10),
            (1, 10),
            (2, 10),
            (1, 10),
            (7, 10),
        ];
        // Both rotations are keywords: the one named first (the smallest id) names the bout.
        let mut names = UnitNames::new([(8, vec![2, 1]), (3, vec![1, 2])], 100);
        assert_eq!(letters(&seq, &mut names, 1)[1].1.keyword, 3);
        // A keyword [1 2 1 2] names the cycle [1 2], as its occurrences are split.
        let mut names = UnitNames::new([(4, vec![1, 2, 1, 2])], 100);
        let out = letters(&seq, &mut names, 1);
        assert_eq!(
            (out[1].1.keyword, out[1].1.letters.as_slice()),
            (100, &[1, 2][..])
        );
        assert_eq!(names.known(&[1, 2]), Some(100));
    }

    #[test]
    fn a_letter_held_over_a_gap_at_a_repetitions_boundary_ends_the_bout() {
        // [1 2 3] with letters of 10 frames; the gap before the next bout of the same unit is
        // labelled as the unit's last letter, 3, held 10 frames longer (a third of a cycle).
        let rep = [(1, 10), (2, 10), (3, 10)];
        let mut held_last = vec![(9, 10)];
        held_last.extend(rep.repeat(3));
        held_last.extend([(1, 10), (2, 10), (3, 20)]);
        held_last.extend(rep.repeat(3));
        held_last.push((9, 10));
        let named = || UnitNames::new([(5, vec![1, 2, 3])], 100);
        assert_eq!(
            ended(&letters(&held_last, &mut named(), 1)),
            [(4, 10, 140), (3, 140, 230)]
        );
        // Labelled as its first letter, 1: the held letter begins the next bout.
        let mut held_first = vec![(9, 10)];
        held_first.extend(rep.repeat(4));
        held_first.extend([(1, 20), (2, 10), (3, 10)]);
        held_first.extend(rep.repeat(2));
        held_first.push((9, 10));
        assert_eq!(
            ended(&letters(&held_first, &mut named(), 1)),
            [(4, 10, 130), (3, 130, 230)]
        );
        // A middle letter that long is the motion's own variation: one bout.
        let mut held_middle = vec![(9, 10)];
        held_middle.extend(rep.repeat(4));
        held_middle.extend([(1, 10), (2, 20), (3, 10)]);
        held_middle.extend(rep.repeat(2));
        held_middle.push((9, 10));
        assert_eq!(
            ended(&letters(&held_middle, &mut named(), 1)),
            [(7, 10, 230)]
        );
    }

    #[test]
    fn one_short_letter_outside_the_cycle_is_a_gap_within_the_bout_and_a_long_one_ends_it() {
        let rep = [(1, 10), (2, 10), (3, 10)];
        let named = || UnitNames::new([(5, vec![1, 2, 3])], 100);
        let with_gap = |gap: FrameIndex| {
            let mut seq = vec![(9, 10)];
            seq.extend(rep.repeat(3));
            seq.push((8, gap));
            seq.extend(rep.repeat(3));
            seq.push((9, 10));
            seq
        };
        // 7 frames <= 0.25 x a cycle of 30: one bout of six over the gap.
        assert_eq!(
            ended(&letters(&with_gap(7), &mut named(), 1)),
            [(6, 10, 197)]
        );
        // 8 frames: two bouts, the second from the letter after the gap.
        assert_eq!(
            ended(&letters(&with_gap(8), &mut named(), 1)),
            [(3, 10, 100), (3, 108, 198)]
        );
    }

    #[test]
    fn a_cycle_counts_when_more_than_half_its_letters_were_seen() {
        // A model that merges a unit's last and first letters reads three repetitions of
        // "8 17 8" as 8 17 8 17 8 17 8: seven letters of the cycle [8 17], three repetitions.
        let seq = [
            (5, 10),
            (8, 10),
            (17, 10),
            (8, 20),
            (17, 10),
            (8, 20),
            (17, 10),
            (8, 10),
            (5, 10),
        ];
        let mut names = UnitNames::new([(2, vec![8, 17])], 100);
        assert_eq!(ended(&letters(&seq, &mut names, 1)), [(3, 10, 100)]);
        // Of a cycle of three, two letters seen count as one more repetition.
        let seq = [
            (9, 10),
            (1, 10),
            (2, 10),
            (3, 10),
            (1, 10),
            (2, 10),
            (3, 10),
            (1, 10),
            (2, 10),
            (9, 10),
        ];
        let mut names = UnitNames::new([(5, vec![1, 2, 3])], 100);
        assert_eq!(ended(&letters(&seq, &mut names, 1)), [(3, 10, 90)]);
    }

    #[test]
    fn a_late_occurrence_just_before_an_open_bout_is_its_first_repetition() {
        let config = BoutsConfig::default();
        let mut t = BoutTracker::new();
        let mut out = Vec::new();
        let mut names = UnitNames::default();
        for (s, e) in [(100, 110), (110, 120)] {
            t.push(rep(1, s, e), &config, &mut names, &mut out);
        }
        // Another keyword's, and one too far before the bout, change nothing.
        t.push(rep(2, 90, 100), &config, &mut names, &mut out);
        t.push(rep(1, 70, 80), &config, &mut names, &mut out);
        t.push(rep(1, 90, 100), &config, &mut names, &mut out);
        t.push(rep(1, 120, 130), &config, &mut names, &mut out);
        t.finish(&mut out);
        let b = &out[1].1;
        assert_eq!((b.count, b.start_frame, b.end_frame), (4, 90, 130));
        assert!((b.period_frames - 10.0).abs() < 1e-12 && b.period_spread_frames < 1e-12);
    }

    #[test]
    fn a_repeated_root_is_found_only_for_whole_repetitions() {
        assert_eq!(repeated_root(&[1, 2, 1, 2, 1, 2]), Some((2, 3)));
        assert_eq!(repeated_root(&[3, 3]), Some((1, 2)));
        assert_eq!(repeated_root(&[1, 2, 1]), None);
        assert_eq!(repeated_root(&[1]), None);
        assert_eq!(repeated_root::<u32>(&[]), None);
    }

    /// A run of `n` frames of a 2-channel cycle of `period` frames plus noise.
    fn periodic(n: usize, period: f64, noise: f64, seed: u64) -> Vec<f64> {
        use rand::RngExt;
        let mut rng = crate::rng::seeded(seed);
        (0..n)
            .flat_map(|t| {
                let ph = std::f64::consts::TAU * t as f64 / period;
                let a = ph.sin() + 0.4 * (2.0 * ph).cos() + noise * (rng.random::<f64>() - 0.5);
                let b = ph.cos() + 3.0 + noise * (rng.random::<f64>() - 0.5);
                [a, b]
            })
            .collect()
    }

    #[test]
    fn the_cycle_of_a_periodic_run_is_found_and_a_drift_or_noise_has_none() {
        for (period, n) in [(12.0, 96), (25.0, 200), (7.5, 60)] {
            let p = run_cycle(&periodic(n, period, 0.3, 1), 2, 3, 0.5).expect("periodic");
            assert!((p - period).abs() <= 0.25, "cycle {p} for {period}");
            assert_eq!(run_count(n, p), (n as f64 / period).round() as u32);
        }
        // A slow drift, white noise, and a run shorter than two cycles of the shortest period.
        let drift: Vec<f64> = (0..100).flat_map(|t| [t as f64 * 0.1, 1.0]).collect();
        assert_eq!(run_cycle(&drift, 2, 3, 0.5), None);
        let noise = periodic(200, 1e9, 5.0, 2);
        assert_eq!(run_cycle(&noise, 2, 3, 0.5), None);
        assert_eq!(run_cycle(&periodic(11, 4.0, 0.0, 3), 2, 6, 0.5), None);
    }
}
