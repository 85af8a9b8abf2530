//! Repetition bouts on a live stream (`src/chunk/bouts.rs` has the method): the stream's
//! keyword occurrences go through a [`BoutTracker`] as they are decided, and the letter being
//! settled is watched for a cycle within its run. Each bout gives two events beside its
//! occurrences: `bout_started` as soon as its second repetition is decided (a periodic run: as
//! soon as two cycles are seen) and `bout_ended` with the count and period when it ends.
//! Everything here is part of the stream's checkpoint, so a resumed stream reports the same
//! bouts.

use serde::{Deserialize, Serialize};

use super::Occurrence;
use super::window::Window;
use crate::chunk::bouts::{BoutTracker, periodic_run_bout, run_count, run_cycle};
use crate::chunk::{Bout, EventKind, StreamChunker, stream::MAX_KEYWORD_LETTERS};
use crate::config::Config;
use crate::frame::FrameIndex;

/// The letter run watched for a cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunWatch {
    symbol: u32,
    start_frame: FrameIndex,
    /// The run is searched again once it is this many frames long.
    next_check: FrameIndex,
    /// Once a cycle was found: the unit's id and the cycle, frames.
    started: Option<(u32, f64)>,
}

/// A stream's bout state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveBouts {
    tracker: BoutTracker,
    run: Option<RunWatch>,
}

/// Letters a stream's bout tracker keeps: enough to follow a bout back from its first decided
/// repetition over the letters settled before it.
const LETTERS_KEPT: usize = 512;

impl Default for LiveBouts {
    fn default() -> Self {
        Self {
            tracker: BoutTracker::with_letter_capacity(LETTERS_KEPT),
            run: None,
        }
    }
}

/// What a stream's bouts need of it to make events: its id, the deciding frame, and the
/// capture times of a span's first frame and its end.
pub(super) struct EventContext<'a> {
    pub stream_id: u32,
    pub decided_frame: FrameIndex,
    pub period_ns: f64,
    /// (start_ns, end_ns) of the frames [start, end).
    pub times: &'a dyn Fn(FrameIndex, FrameIndex) -> (u64, u64),
    /// The frame spans of the letters of an occurrence starting at a frame, in order.
    pub letter_spans: &'a dyn Fn(FrameIndex, usize) -> Option<Vec<(FrameIndex, FrameIndex)>>,
}

impl EventContext<'_> {
    fn event(&self, kind: EventKind, b: &Bout) -> Option<Occurrence> {
        if b.letters.is_empty() || b.letters.len() > MAX_KEYWORD_LETTERS {
            return None;
        }
        let (start_ns, end_ns) = (self.times)(b.start_frame, b.end_frame);
        Some(Occurrence {
            stream_id: self.stream_id,
            word: crate::chunk::Occurrence {
                keyword: b.keyword,
                letters: b.letters.clone(),
                start_letter: 0,
                start_frame: b.start_frame,
                end_frame: b.end_frame,
            },
            start_ns,
            end_ns,
            decided_frame: self.decided_frame,
            kind,
            count: b.count,
            period_ns: (b.period_frames * self.period_ns).round() as u64,
            period_spread_ns: (b.period_spread_frames * self.period_ns).round() as u64,
        })
    }
}

impl LiveBouts {
    /// Takes the occurrences the chunker just decided (`new`) and returns the bout events they
    /// decide; `horizon` is the end of the frames the chunker has decided (a bout whose next
    /// repetition can no longer follow ends); `flush` ends the stream.
    pub(super) fn on_occurrences(
        &mut self,
        new: &[Occurrence],
        chunker: &mut StreamChunker,
        horizon: Option<FrameIndex>,
        flush: bool,
        config: &Config,
        ctx: &EventContext<'_>,
    ) -> Vec<Occurrence> {
        let cfg = &config.bouts;
        let mut found = Vec::new();
        for o in new {
            let w = &o.word;
            let spans = || (ctx.letter_spans)(w.start_frame, w.letters.len());
            self.tracker
                .push_occurrence(w, spans, cfg, chunker, &mut found);
        }
        if flush {
            self.tracker.finish(&mut found);
        } else if let Some(h) = horizon {
            self.tracker.idle(h, cfg, &mut found);
        }
        found
            .iter()
            .filter_map(|(kind, b)| ctx.event(*kind, b))
            .collect()
    }

    /// Takes a letter the stream settled (symbol, first frame, one past the last): a bout that
    /// follows its letters grows by it or ends, or the newest letters open one.
    pub(super) fn on_letter(
        &mut self,
        letter: (u32, FrameIndex, FrameIndex),
        chunker: &mut StreamChunker,
        config: &Config,
        ctx: &EventContext<'_>,
        out: &mut Vec<Occurrence>,
    ) {
        let mut found = Vec::new();
        let cfg = &config.bouts;
        let min_period = (cfg.min_period_s * config.keywords.frame_rate_hz).ceil() as FrameIndex;
        self.tracker
            .push_letter(letter, chunker, cfg, min_period, &mut found);
        out.extend(found.iter().filter_map(|(kind, b)| ctx.event(*kind, b)));
    }

    /// Watches the letter being settled (`symbol` over frames [start, end)) for a cycle in its
    /// frames still in `window`: a `bout_started` the first time one is found. `closed`: the
    /// run ended there (its `bout_ended`, or both events if the cycle shows only now).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn watch_run(
        &mut self,
        symbol: u32,
        start: FrameIndex,
        end: FrameIndex,
        closed: bool,
        window: Option<&Window>,
        chunker: &mut StreamChunker,
        config: &Config,
        ctx: &EventContext<'_>,
        out: &mut Vec<Occurrence>,
    ) {
        let cfg = &config.bouts;
        if !cfg.periodic_runs {
            return;
        }
        let rate = config.keywords.frame_rate_hz;
        let min_run = ((cfg.min_run_s * rate).ceil() as FrameIndex).max(1);
        if self
            .run
            .as_ref()
            .is_none_or(|r| r.symbol != symbol || r.start_frame != start)
        {
            self.run = Some(RunWatch {
                symbol,
                start_frame: start,
                next_check: min_run,
                started: None,
            });
        }
        let run = self.run.as_mut().expect("set above");
        let n = end.saturating_sub(start);
        if n >= run.next_check || (closed && n >= min_run) {
            // Searched again each time the run grew by a quarter, and at its end.
            run.next_check = n + n / 4 + 1;
            let min_period = (cfg.min_period_s * rate).ceil() as usize;
            let dims = window.map_or(0, Window::n_dims);
            let cycle = window
                .map(|w| w.frames_of(start, end))
                .and_then(|f| run_cycle(f, dims, min_period, cfg.min_autocorrelation));
            if let Some(period) = cycle {
                match &mut run.started {
                    Some((_, p)) => *p = period,
                    None => {
                        if let Some(id) = chunker.unit_id(&[symbol]) {
                            run.started = Some((id, period));
                            let b = Bout {
                                end_frame: (start + (2.0 * period).round() as FrameIndex).min(end),
                                period_frames: period,
                                ..periodic_run_bout(id, symbol, start, end, 2)
                            };
                            out.extend(ctx.event(EventKind::BoutStarted, &b));
                        }
                    }
                }
            }
        }
        if closed {
            if let Some((id, period)) = run.started {
                let count = run_count(n as usize, period);
                let b = periodic_run_bout(id, symbol, start, end, count);
                out.extend(ctx.event(EventKind::BoutEnded, &b));
            }
            self.run = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use crate::chunk::EventKind;
    use crate::config::Config;
    use crate::online::run_recording;
    use crate::synth::{SynthSpec, Synthetic};

    #[test]
    fn most_bouts_of_planted_units_start_within_two_repetitions_and_end_with_their_count() {
        // Recordings of 4 minutes with each planted unit performed 3-10 times back to back.
        // Measured over seeds 1-10: of 226 bouts, 209 (92%) started within two repetitions and
        // 206 (91%) ended with their exact count; per seed, started / exact of bouts: 23/23 of
        // 23, 11/12 of 20, 22/25 of 26, 22/21 of 23, 25/25 of 25, 21/20 of 21, 23/22 of 24,
        // 22/21 of 22, 20/18 of 22, 20/19 of 20. (Seed 2's model reads a unit as two letters in
        // turn, whose bouts start at their third cycle, and the filler between two bouts of a
        // unit as the unit's own letter.) An off-by-one count or a bout that never ends fails
        // this.
        let (mut n, mut started, mut exact) = (0, 0, 0);
        for seed in 1..=10 {
            let s = Synthetic::generate(&SynthSpec {
                seed,
                n_frames: 14_400,
                repetitions: [3, 10],
                ..SynthSpec::default()
            });
            let run = run_recording(Arc::new(Config::default()), 0, &s.recording).unwrap();
            let events: Vec<(EventKind, u64, u64, u32)> = run
                .bouts
                .iter()
                .map(|o| (o.kind, o.word.start_frame, o.word.end_frame, o.count))
                .collect();
            let (k, st, ex) = s.bout_recovery(&events);
            eprintln!("seed {seed}: {k} bouts, {st} started in time, {ex} exact counts");
            (n, started, exact) = (n + k, started + st, exact + ex);
        }
        assert!(n >= 200, "{n} bouts");
        assert!(
            started as f64 >= 0.88 * n as f64,
            "{started} of {n} started in time"
        );
        assert!(
            exact as f64 >= 0.88 * n as f64,
            "{exact} of {n} counted exactly"
        );
    }
}
