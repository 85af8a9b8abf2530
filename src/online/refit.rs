//! A young stream refits itself (`[window] refit_at_s`): at each of the given ages it runs the
//! batch pipeline over every frame it has had and continues from that fit, as a stream started
//! from a model file does (docs/model.md, "A young stream refits itself").
//!
//! A stream's first model sees one window; a batch fit sees all of the stream so far, every
//! state's frames at once, with its own reduction. The refit's keywords are new keywords of a
//! new model, so each takes the id of the stream's events that share most of its frames
//! ([`match_ids`]): the ids a controller acts on keep their meaning across the refit. The live
//! side does not depend on the batch side: the binary hands the batch pipeline in as a
//! [`BatchFit`] (`offline::live_model::refit`).

use std::collections::{BTreeMap, VecDeque};

use super::FrameView;
use super::pipeline::StreamModelState;
use crate::config::Config;
use crate::frame::{FrameIndex, Recording, row};

/// What a batch fit of a stream's frames gives the stream.
#[derive(Debug, Clone)]
pub struct Refitted {
    /// The state the stream continues from (its letters' frames are rows of the fitted frames).
    pub state: StreamModelState,
    /// Every keyword occurrence of the fit: keyword id, first row, one past the last row.
    pub occurrences: Vec<(u32, FrameIndex, FrameIndex)>,
}

/// The batch pipeline a stream refits with: a fit of every frame of the recording, whose
/// live model remembers (holds in its memory) only its first `remembered` rows: the stream
/// feeds the others to the refitted model again, and a frame must not count twice.
pub type BatchFit = fn(&Recording, usize, &Config) -> crate::Result<Refitted>;

/// A stream's refit schedule and what a refit needs: its raw frames and the events it reported.
#[derive(Debug, Clone)]
pub(super) struct Refit {
    fit: BatchFit,
    /// Frames at which the next refits are due, ascending.
    due_at: VecDeque<usize>,
    n_values: usize,
    /// Every frame the stream has had, as received, row-major.
    values: Vec<f32>,
    /// Their sequence numbers.
    sequences: Vec<u64>,
    /// Their capture times, ns.
    capture_ns: Vec<u64>,
    /// The stream's reported occurrences: first frame, one past the last, keyword id.
    reported: Vec<(u64, u64, u32)>,
}

/// A young stream's refits as a daemon checkpoint holds them: the refits still due and everything
/// they need.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RefitState {
    /// Frames at which the refits still due are due, ascending.
    pub due_at: Vec<usize>,
    /// Every frame the stream has had, row-major, as the bits of the f32 values received (so
    /// they come back exactly).
    pub value_bits: Vec<u32>,
    /// Their sequence numbers.
    pub sequences: Vec<u64>,
    /// Their capture times, ns.
    pub capture_ns: Vec<u64>,
    /// The stream's reported occurrences: first frame, one past the last, keyword id.
    pub reported: Vec<(u64, u64, u32)>,
}

impl Refit {
    /// What a checkpoint keeps of the refits ([`Refit::restore`] continues them).
    pub(super) fn state(&self) -> RefitState {
        RefitState {
            due_at: self.due_at.iter().copied().collect(),
            value_bits: self.values.iter().map(|v| v.to_bits()).collect(),
            sequences: self.sequences.clone(),
            capture_ns: self.capture_ns.clone(),
            reported: self.reported.clone(),
        }
    }

    /// The refits of a checkpoint, checked against `config`'s schedule for a stream of
    /// `n_values` channels: the refits due are the schedule's last ones, the frames are fewer
    /// than the last is due at, of `n_values` finite values each.
    pub(super) fn restore(
        fit: BatchFit,
        config: &Config,
        n_values: usize,
        state: RefitState,
    ) -> Result<Self, String> {
        let mut refit = Self::new(fit, config, n_values)
            .ok_or("refits saved, but the config schedules none")?;
        let n = state.sequences.len();
        let schedule: Vec<usize> = refit.due_at.iter().copied().collect();
        if state.due_at.is_empty() || !schedule.ends_with(&state.due_at) {
            return Err(format!(
                "refits due at frames {:?}, the config's schedule is {schedule:?}",
                state.due_at
            ));
        }
        if n > *schedule.last().unwrap_or(&0)
            || state.value_bits.len() != n * n_values
            || state.capture_ns.len() != n
        {
            return Err(format!(
                "{n} frames kept for refits of {} values ({} values, {} capture times)",
                n_values,
                state.value_bits.len(),
                state.capture_ns.len()
            ));
        }
        if let Some(v) = state
            .value_bits
            .iter()
            .find(|&&b| !f32::from_bits(b).is_finite())
        {
            return Err(format!(
                "a frame value kept for refits is {}",
                f32::from_bits(*v)
            ));
        }
        refit.due_at = state.due_at.into();
        refit
            .values
            .extend(state.value_bits.iter().map(|&b| f32::from_bits(b)));
        refit.sequences.extend(state.sequences);
        refit.capture_ns.extend(state.capture_ns);
        refit.reported = state.reported;
        Ok(refit)
    }

    /// The schedule of `config` for a stream of `n_values` channels (`None` when it is empty).
    /// The frames are reserved up to the last refit, so recording them allocates nothing.
    pub(super) fn new(fit: BatchFit, config: &Config, n_values: usize) -> Option<Self> {
        let rate = config.keywords.frame_rate_hz;
        let due_at: VecDeque<usize> = config
            .window
            .refit_at_s
            .iter()
            .map(|&s| (s * rate).round() as usize)
            .collect();
        let last = *due_at.back()?;
        Some(Self {
            fit,
            due_at,
            n_values,
            values: Vec::with_capacity(last * n_values),
            sequences: Vec::with_capacity(last),
            capture_ns: Vec::with_capacity(last),
            reported: Vec::new(),
        })
    }

    /// Keeps one received frame.
    pub(super) fn record(&mut self, frame: &FrameView<'_>) {
        self.values.extend_from_slice(frame.values);
        self.sequences.push(frame.sequence);
        self.capture_ns.push(frame.capture_ns);
    }

    /// The kept frames from row `from` on.
    pub(super) fn frames_from(&self, from: usize) -> impl Iterator<Item = FrameView<'_>> {
        let rows = self.values.chunks_exact(self.n_values).skip(from);
        rows.zip(&self.sequences[from..])
            .zip(&self.capture_ns[from..])
            .map(|((values, &sequence), &capture_ns)| FrameView {
                sequence,
                capture_ns,
                values,
            })
    }

    /// Keeps one reported occurrence.
    pub(super) fn reported(&mut self, start_frame: u64, end_frame: u64, keyword_id: u32) {
        self.reported.push((start_frame, end_frame, keyword_id));
    }

    /// Whether a refit is due.
    pub(super) fn is_due(&self) -> bool {
        self.due_at
            .front()
            .is_some_and(|&n| self.sequences.len() >= n)
    }

    /// Frames kept so far.
    pub(super) fn n_frames(&self) -> usize {
        self.sequences.len()
    }

    /// Whether no refit is left (the frames can go).
    pub(super) fn is_done(&self) -> bool {
        self.due_at.is_empty()
    }

    /// Runs the due refit on every frame so far: the state to continue from and the row of the
    /// first frame it has not decided, which the stream feeds it again. That row is where the
    /// stream's last reported occurrence ended, or `window_frames` back if that is older: the
    /// fit's letters from there on are dropped and its memory holds only the frames before it,
    /// so the refitted stream labels and reports the frames the old model had not yet reported,
    /// no unit in progress is cut, and no frame counts twice in the posterior. The state's
    /// letters' frames are sequence numbers, its keywords renumbered by [`match_ids`] (new ones
    /// from `next_id`, the first id the stream has not used).
    pub(super) fn run(
        &mut self,
        config: &Config,
        name: String,
        next_id: u32,
        window_frames: usize,
    ) -> crate::Result<(StreamModelState, usize)> {
        while self.is_due() {
            self.due_at.pop_front();
        }
        let rec = Recording {
            name,
            path: std::path::PathBuf::new(),
            n_dims: self.n_values,
            values: self.values.iter().map(|&v| f64::from(v)).collect(),
            channels: None,
            frame_rate_hz: Some(config.keywords.frame_rate_hz),
        };
        let seq = &self.sequences;
        let last_reported = self.reported.iter().map(|r| r.1).max().unwrap_or(0);
        let window_start = seq.len().saturating_sub(window_frames);
        let from = window_start.max(seq.partition_point(|&s| s < last_reported));
        let Refitted {
            mut state,
            occurrences,
        } = (self.fit)(&rec, from, config)?;
        let frames = |start: FrameIndex, end: FrameIndex| (seq[row(start)], seq[row(end) - 1] + 1);
        for l in &mut state.chunker.letters {
            (l.start_frame, l.end_frame) = frames(l.start_frame, l.end_frame);
        }
        let fitted: Vec<(u32, u64, u64)> = occurrences
            .iter()
            .map(|&(id, start, end)| {
                let (start, end) = frames(start, end);
                (id, start, end)
            })
            .collect();
        let ids = match_ids(&fitted, &self.reported, next_id);
        renumber(&mut state, &ids, next_id);
        let cut = seq.get(from).copied().unwrap_or(u64::MAX);
        cut_history(&mut state, cut);
        Ok((state, from))
    }
}

/// Drops the letters of the state's chunker history that end after frame `cut`, so the stream
/// labels those frames itself; the history is decided up to there, with a separator at its end.
fn cut_history(state: &mut StreamModelState, cut: u64) {
    let c = &mut state.chunker;
    let keep = c.letters.partition_point(|l| l.end_frame <= cut);
    c.letters.truncate(keep);
    c.bounds.truncate(keep);
    c.doc_ends.truncate(keep);
    if let Some(b) = c.bounds.last_mut() {
        *b = true;
    }
    c.n_pushed = c.offset + keep as u64;
    c.decided = c.n_pushed;
    let end = c.n_pushed;
    c.reported.retain_mut(|r| {
        r.1 = r.1.min(end);
        r.0 < r.1
    });
    c.reported_keywords.retain(|&(first, _, _)| first < end);
}

/// The id each keyword of a refit takes: if the stream reported at least half of its frames
/// (under any ids), the id that shares the most frames with it (largest overlaps first, one
/// keyword per id); any other keyword a new id from `next_id` up, in the fit's id order.
/// `fitted`: (the fit's keyword id, first frame, one past the last); `reported`: (first frame,
/// one past the last, keyword id).
pub fn match_ids(
    fitted: &[(u32, u64, u64)],
    reported: &[(u64, u64, u32)],
    next_id: u32,
) -> BTreeMap<u32, u32> {
    let mut frames: BTreeMap<u32, u64> = BTreeMap::new();
    let mut shared: BTreeMap<(u32, u32), u64> = BTreeMap::new();
    let mut by_start: Vec<(u64, u64, u32)> = reported.to_vec();
    by_start.sort_unstable();
    let longest = by_start.iter().map(|r| r.1 - r.0).max().unwrap_or(0);
    for &(k, start, end) in fitted {
        *frames.entry(k).or_default() += end - start;
        // Reported occurrences that can overlap [start, end) start in [start - longest, end).
        let from = by_start.partition_point(|r| r.0 + longest < start);
        for &(a, b, id) in by_start[from..].iter().take_while(|r| r.0 < end) {
            let n = end.min(b).saturating_sub(start.max(a));
            if n > 0 {
                *shared.entry((k, id)).or_default() += n;
            }
        }
    }
    let mut pairs: Vec<(u64, u32, u32)> = shared.iter().map(|(&(k, id), &n)| (n, k, id)).collect();
    // Largest overlap first; ties in id order, so the result does not depend on map order.
    pairs.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    // A keyword most of whose frames were reported (under one id or several: the old model
    // may have split a motion between a keyword and its form with context) is that motion.
    let mut covered: BTreeMap<u32, u64> = BTreeMap::new();
    for (&(k, _), &n) in &shared {
        *covered.entry(k).or_default() += n;
    }
    let mut ids = BTreeMap::new();
    let mut taken = std::collections::BTreeSet::new();
    for (_, k, id) in pairs {
        if 2 * covered[&k] >= frames[&k] && !ids.contains_key(&k) && taken.insert(id) {
            ids.insert(k, id);
        }
    }
    let mut next = next_id;
    for &k in frames.keys() {
        ids.entry(k).or_insert_with(|| {
            next += 1;
            next - 1
        });
    }
    ids
}

/// Gives the state's keywords the ids of `ids` (a keyword of its registry without occurrences
/// gets a new one too) and keeps every id below the new ones retired.
fn renumber(state: &mut StreamModelState, ids: &BTreeMap<u32, u32>, next_id: u32) {
    let c = &mut state.chunker;
    let mut next = ids
        .values()
        .map(|&id| id + 1)
        .max()
        .unwrap_or(0)
        .max(next_id);
    let mut ids = ids.clone();
    for (_, id) in &mut c.registry {
        *id = *ids.entry(*id).or_insert_with(|| {
            next += 1;
            next - 1
        });
    }
    c.reported_keywords
        .retain(|(_, id, _)| ids.contains_key(id));
    c.keyword_memory.retain(|(id, _)| ids.contains_key(id));
    let ids_of = c
        .reported_keywords
        .iter_mut()
        .map(|(_, id, _)| id)
        .chain(c.keyword_memory.iter_mut().map(|(id, _)| id));
    for id in ids_of {
        if let Some(&to) = ids.get(id) {
            *id = to;
        }
    }
    c.next_id = next;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refit_keyword_takes_the_id_of_the_events_it_overlaps_and_a_new_one_gets_a_new_id() {
        // Reported: id 4 at [0, 10) and [30, 40), id 7 at [10, 20).
        let reported = [(0, 10, 4), (10, 20, 7), (30, 40, 4)];
        // Fit keyword 0 matches id 4's frames, keyword 1 id 7's (8 of its 10 frames), keyword 2
        // is new (no reported frames), keyword 3 overlaps id 7 on 2 of its 10 frames only.
        let fitted = [
            (0, 1, 10),
            (0, 31, 40),
            (1, 12, 22),
            (2, 50, 60),
            (3, 18, 28),
        ];
        let ids = match_ids(&fitted, &reported, 9);
        assert_eq!(ids, BTreeMap::from([(0, 4), (1, 7), (2, 9), (3, 10)]));
    }

    #[test]
    fn a_motion_reported_under_two_ids_keeps_the_one_sharing_most() {
        // The old model split a motion between ids 1 and 3 (a keyword and its form with a
        // letter of context); neither covers half of the refit keyword, both together do.
        let reported = [(0, 4, 1), (4, 10, 3), (20, 24, 1), (24, 30, 3)];
        let fitted = [(0, 0, 12), (0, 20, 32)];
        assert_eq!(match_ids(&fitted, &reported, 8), BTreeMap::from([(0, 3)]));
        // Reported on less than half of its frames: a new motion.
        assert_eq!(
            match_ids(&[(0, 0, 60)], &reported, 8),
            BTreeMap::from([(0, 8)])
        );
    }

    #[test]
    fn one_reported_id_goes_to_one_refit_keyword_the_one_sharing_most() {
        let reported = [(0, 20, 3)];
        let fitted = [(0, 0, 8), (1, 8, 20)];
        // Both lie inside id 3's event; keyword 1 shares 12 frames, keyword 0 8.
        assert_eq!(
            match_ids(&fitted, &reported, 5),
            BTreeMap::from([(0, 5), (1, 3)])
        );
        assert!(match_ids(&[], &reported, 5).is_empty());
    }
}
