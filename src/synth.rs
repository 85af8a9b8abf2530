//! Seeded synthetic data: double-articulation recordings with planted unit motions and span
//! scores ([`Synthetic`]), and plain sticky Gaussian HMM chains ([`sticky_gaussian_hmm`]); both
//! draw from the same helpers (standard normals, random orthonormal matrices).
//!
//! The generative story mirrors the seed study's assumption (sec. 2.1): an *elemental motion*
//! is a Gaussian in joint space (frames drawn i.i.d. around its mean), a *unit motion* is a fixed
//! left-to-right sequence of elemental motions, and a performance is unit motions separated by
//! fillers (a few random elemental motions from states no unit uses). Letter durations vary, so
//! occurrences of one unit differ in length. State means live in a low-rank subspace
//! (`n_latent` dims mapped linearly to `n_channels` joint channels), so PCA has structure to find.
//!
//! [`Synthetic::planted_spans`] gives the planted occurrences as
//! [`Span`](crate::metrics::Span)s for [`unit_motion_scores`](crate::metrics::unit_motion_scores).

use std::io::Write;
use std::path::PathBuf;

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::frame::Recording;
use crate::rng::SeedRng;

mod hmm;
pub use hmm::{SyntheticHmm, smooth_pose_chain, sticky_gaussian_hmm, sticky_var_chain};

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthSpec {
    /// Seed of the generator.
    pub seed: u64,
    /// Joint channels per frame, D.
    pub n_channels: usize,
    /// Dimension of the subspace the state means live in.
    pub n_latent: usize,
    /// Frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Length of the recording in frames (the last unit occurrence ends before it).
    pub n_frames: usize,
    /// Unit motions planted.
    pub n_units: usize,
    /// Letters (elemental motions) per unit motion.
    pub letters_per_unit: usize,
    /// Elemental-motion states used only by fillers.
    pub n_filler_states: usize,
    /// Shortest letter duration, frames.
    pub min_letter_frames: usize,
    /// Longest letter duration, frames.
    pub max_letter_frames: usize,
    /// Fewest filler letters between two unit occurrences.
    pub min_filler_letters: usize,
    /// Most filler letters between two unit occurrences.
    pub max_filler_letters: usize,
    /// Standard deviation of the state means (per latent dim).
    pub mean_scale: f64,
    /// Standard deviation of the per-frame noise (per channel).
    pub noise_sd: f64,
    /// Phases in time order, each with the units it performs (empty = a rest: the first filler
    /// state held for the whole phase); their frames add up to the recording's length, which
    /// replaces `n_frames`. Empty: one phase of every unit over `n_frames`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub schedule: Vec<Phase>,
    /// Each planted unit is performed this many times back to back (a bout), drawn uniformly
    /// from the range; `[1, 1]`: once.
    #[serde(default = "once", skip_serializing_if = "is_once")]
    pub repetitions: [usize; 2],
}

fn once() -> [usize; 2] {
    [1, 1]
}

fn is_once(r: &[usize; 2]) -> bool {
    *r == once()
}

/// One phase of a [`SynthSpec::schedule`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Phase {
    /// Length, frames.
    pub frames: usize,
    /// The units performed in it (indices below `n_units`); empty = a rest.
    pub units: Vec<usize>,
}

impl Default for SynthSpec {
    fn default() -> Self {
        Self {
            seed: 7,
            n_channels: 16,
            n_latent: 3,
            frame_rate_hz: 60.0,
            n_frames: 4800,
            n_units: 3,
            letters_per_unit: 3,
            n_filler_states: 4,
            min_letter_frames: 24,
            max_letter_frames: 36,
            min_filler_letters: 1,
            max_filler_letters: 1,
            mean_scale: 1.0,
            noise_sd: 0.08,
            schedule: Vec::new(),
            repetitions: once(),
        }
    }
}

/// Units that come back: how a run's events identify them ([`Synthetic::phase_identity`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseIdentity {
    /// Matched / planted occurrences, per phase of the schedule.
    pub recall: Vec<f64>,
    /// Planted occurrences in the last phase of units matched in the first.
    pub returning: usize,
    /// Of those, the share matched by an event with a keyword id its unit had in the first phase.
    pub returning_with_first_id: f64,
    /// Distinct keyword ids of matched events per planted unit.
    pub keywords_per_unit: f64,
    /// Per unit, its matched events per keyword id, each with the phase of its first match.
    pub ids: std::collections::BTreeMap<usize, std::collections::BTreeMap<u32, (usize, usize)>>,
}

impl SynthSpec {
    /// Units 0 and 1 for 60 s, unit 2 alone for 60 s, a rest of `pause_s` seconds (none at 0),
    /// then units 0 and 1 again for 60 s: units return after a phase away longer than the window.
    pub fn returning(seed: u64, pause_s: f64) -> Self {
        let base = SynthSpec::default();
        let s = |sec: f64| (sec * base.frame_rate_hz) as usize;
        let mut schedule = vec![
            Phase {
                frames: s(60.0),
                units: vec![0, 1],
            },
            Phase {
                frames: s(60.0),
                units: vec![2],
            },
        ];
        if pause_s > 0.0 {
            schedule.push(Phase {
                frames: s(pause_s),
                units: Vec::new(),
            });
        }
        schedule.push(Phase {
            frames: s(60.0),
            units: vec![0, 1],
        });
        SynthSpec {
            seed,
            schedule,
            ..base
        }
    }
}

/// One planted occurrence of a unit motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Planted {
    /// Which unit motion (index into [`Synthetic::units`]).
    pub unit: usize,
    /// First frame.
    pub start_frame: u64,
    /// One past the last frame.
    pub end_frame: u64,
}

/// A generated recording and its ground truth.
#[derive(Debug, Clone)]
pub struct Synthetic {
    /// What was generated.
    pub spec: SynthSpec,
    /// The frames.
    pub recording: Recording,
    /// The true elemental-motion state of each frame.
    pub labels: Vec<u32>,
    /// Each unit motion's letters (state indices).
    pub units: Vec<Vec<u32>>,
    /// The planted occurrences, in time order.
    pub planted: Vec<Planted>,
}

/// The ground truth as written next to a generated CSV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The spec (with its seed) that regenerates the recording.
    pub spec: SynthSpec,
    /// Each unit motion's letters.
    pub units: Vec<Vec<u32>>,
    /// The planted occurrences.
    pub planted: Vec<Planted>,
}

impl Truth {
    /// The planted occurrences as frame spans.
    pub fn planted_spans(&self) -> Vec<crate::metrics::Span> {
        self.planted
            .iter()
            .map(|p| crate::metrics::Span {
                start: p.start_frame,
                end: p.end_frame,
            })
            .collect()
    }
}

/// One standard normal draw.
fn normal(rng: &mut SeedRng) -> f64 {
    Distribution::<f64>::sample(&StandardNormal, rng)
}

/// A `rows` × min(`rows`, `cols`) matrix with orthonormal columns: the Q of the QR factorization
/// of a `rows` × `cols` matrix of standard normal draws, filled column by column.
fn random_orthonormal(rng: &mut SeedRng, rows: usize, cols: usize) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::<f64>::from_fn(rows, cols, |_, _| normal(rng))
        .qr()
        .q()
}

/// The mean of every elemental-motion state (units' states first, then fillers'), in joint
/// channels: whitened latent means scaled by `mean_scale` and mapped to the channels.
fn state_means(spec: &SynthSpec, rng: &mut SeedRng) -> Vec<Vec<f64>> {
    let n_states = spec.n_units * spec.letters_per_unit + spec.n_filler_states;
    // An orthonormal map latent -> channels, and state means whitened in the latent space
    // (their sample covariance is mean_scale² I), so every latent direction carries the same
    // share of the variance and PCA has a clear subspace to find.
    let map = random_orthonormal(rng, spec.n_channels, spec.n_latent);
    let mut z = nalgebra::DMatrix::<f64>::from_fn(n_states, spec.n_latent, |_, _| normal(rng));
    let centre = z.row_mean();
    for mut row in z.row_iter_mut() {
        row -= &centre;
    }
    let cov = z.transpose() * &z / n_states as f64;
    if let Some(chol) = cov.cholesky() {
        // z L^-T has identity sample covariance.
        let l_inv_t = chol.inverse().cholesky().map_or_else(
            || nalgebra::DMatrix::identity(spec.n_latent, spec.n_latent),
            |c| c.l(),
        );
        z = &z * l_inv_t;
    }
    (0..n_states)
        .map(|k| {
            (0..spec.n_channels)
                .map(|c| {
                    (0..spec.n_latent)
                        .map(|l| map[(c, l)] * spec.mean_scale * z[(k, l)])
                        .sum()
                })
                .collect()
        })
        .collect()
}

/// Each unit motion's letters: units use disjoint states 0..n_units·letters_per_unit in
/// order; fillers use the rest.
fn unit_letters(spec: &SynthSpec) -> Vec<Vec<u32>> {
    (0..spec.n_units)
        .map(|u| {
            (0..spec.letters_per_unit)
                .map(|l| (u * spec.letters_per_unit + l) as u32)
                .collect()
        })
        .collect()
}

/// A letter's duration, frames: uniform from `min_letter_frames` to `max_letter_frames`.
fn letter_len(spec: &SynthSpec, rng: &mut SeedRng) -> usize {
    rng.random_range(spec.min_letter_frames..=spec.max_letter_frames)
}

/// The state of every frame over the `phases`, and the unit occurrences planted in them: in
/// each phase, fillers and its `units` alternate until the next unit would pass its end (a
/// rest holds the first filler state instead).
fn plant_labels(
    spec: &SynthSpec,
    phases: &[Phase],
    units: &[Vec<u32>],
    rng: &mut SeedRng,
) -> (Vec<u32>, Vec<Planted>) {
    let n_unit_states = spec.n_units * spec.letters_per_unit;
    let n_states = n_unit_states + spec.n_filler_states;
    let n_frames: usize = phases.iter().map(|p| p.frames).sum();
    let mut labels = Vec::with_capacity(n_frames);
    let mut planted = Vec::new();
    let mut last_state = u32::MAX;
    let max_unit_len = spec.letters_per_unit * spec.max_letter_frames;
    let mut phase_end = 0;
    for phase in phases {
        phase_end += phase.frames;
        if phase.units.is_empty() {
            let rest = n_unit_states.min(n_states - 1) as u32;
            labels.extend(std::iter::repeat_n(rest, phase_end - labels.len()));
            last_state = rest;
            continue;
        }
        loop {
            filler_letters(spec, &mut labels, &mut last_state, rng);
            if labels.len() + max_unit_len > phase_end {
                break;
            }
            let unit = phase.units[rng.random_range(0..phase.units.len())];
            // The RNG draws a count only for bouts, so specs without them generate as before.
            let [lo, hi] = spec.repetitions;
            let reps = if hi > 1 {
                rng.random_range(lo.max(1)..=hi.max(lo).max(1))
            } else {
                1
            };
            if labels.len() + reps * max_unit_len > phase_end {
                break;
            }
            for _ in 0..reps {
                let start = labels.len();
                for &s in &units[unit] {
                    let len = letter_len(spec, rng);
                    labels.extend(std::iter::repeat_n(s, len));
                    last_state = s;
                }
                planted.push(Planted {
                    unit,
                    start_frame: start as u64,
                    end_frame: labels.len() as u64,
                });
            }
        }
        // Fill up to the phase's end with the last state.
        labels.truncate(phase_end);
        while labels.len() < phase_end {
            labels.push(last_state);
        }
    }
    (labels, planted)
}

/// Appends a filler to `labels`: `min_filler_letters` to `max_filler_letters` letters of
/// filler states, none repeating the one before it (`last_state`, updated) unless there is
/// only one filler state.
fn filler_letters(
    spec: &SynthSpec,
    labels: &mut Vec<u32>,
    last_state: &mut u32,
    rng: &mut SeedRng,
) {
    let n_unit_states = spec.n_units * spec.letters_per_unit;
    let n_fill = rng.random_range(spec.min_filler_letters..=spec.max_filler_letters);
    for _ in 0..n_fill {
        if spec.n_filler_states == 0 {
            break;
        }
        let mut s;
        loop {
            s = (n_unit_states + rng.random_range(0..spec.n_filler_states)) as u32;
            if s != *last_state || spec.n_filler_states == 1 {
                break;
            }
        }
        let len = letter_len(spec, rng);
        labels.extend(std::iter::repeat_n(s, len));
        *last_state = s;
    }
}

impl Synthetic {
    /// Generates a recording from `spec` (the same spec gives the same recording).
    pub fn generate(spec: &SynthSpec) -> Self {
        let mut rng = crate::rng::seeded(spec.seed);
        let means = state_means(spec, &mut rng);
        let units = unit_letters(spec);
        let phases = if spec.schedule.is_empty() {
            vec![Phase {
                frames: spec.n_frames,
                units: (0..spec.n_units).collect(),
            }]
        } else {
            spec.schedule.clone()
        };
        let (labels, planted) = plant_labels(spec, &phases, &units, &mut rng);
        let mut values = Vec::with_capacity(labels.len() * spec.n_channels);
        for &s in &labels {
            for m in &means[s as usize] {
                values.push(m + spec.noise_sd * normal(&mut rng));
            }
        }
        let recording = Recording {
            name: format!("synthetic-seed{}", spec.seed),
            path: PathBuf::new(),
            n_dims: spec.n_channels,
            values,
            channels: Some((0..spec.n_channels).map(|c| format!("ch{c}")).collect()),
            frame_rate_hz: Some(spec.frame_rate_hz),
        };
        Self {
            spec: spec.clone(),
            recording,
            labels,
            units,
            planted,
        }
    }

    /// How events (span, keyword id) identify the planted units phase by phase (one-to-one
    /// matching, r_c >= `min_rc`): see [`PhaseIdentity`].
    pub fn phase_identity(
        &self,
        events: &[(crate::metrics::Span, u32)],
        min_rc: f64,
    ) -> PhaseIdentity {
        use std::collections::{BTreeMap, BTreeSet};
        let spans: Vec<crate::metrics::Span> = events.iter().map(|e| e.0).collect();
        let sc = crate::metrics::unit_motion_scores(&self.planted_spans(), &spans, min_rc);
        let ends: Vec<u64> = self
            .spec
            .schedule
            .iter()
            .scan(0u64, |end, p| {
                *end += p.frames as u64;
                Some(*end)
            })
            .collect();
        let n_phases = ends.len().max(1);
        let phase_of = |frame: u64| ends.iter().position(|&e| frame < e).unwrap_or(n_phases - 1);
        let mut first_ids: BTreeMap<usize, BTreeSet<u32>> = BTreeMap::new();
        let mut all_ids: BTreeMap<usize, BTreeSet<u32>> = BTreeMap::new();
        let (mut matched, mut planted) = (vec![0usize; n_phases], vec![0usize; n_phases]);
        for p in &self.planted {
            planted[phase_of(p.start_frame)] += 1;
        }
        let mut id_of_segment = BTreeMap::new();
        let mut ids: BTreeMap<usize, BTreeMap<u32, (usize, usize)>> = BTreeMap::new();
        for m in &sc.matches {
            let p = self.planted[m.segment];
            let id = events[m.event].1;
            let phase = phase_of(p.start_frame);
            matched[phase] += 1;
            if phase == 0 {
                first_ids.entry(p.unit).or_default().insert(id);
            }
            all_ids.entry(p.unit).or_default().insert(id);
            id_of_segment.insert(m.segment, id);
            let e = ids
                .entry(p.unit)
                .or_default()
                .entry(id)
                .or_insert((0, phase));
            e.0 += 1;
            e.1 = e.1.min(phase);
        }
        let (mut returning, mut kept) = (0usize, 0usize);
        for (i, p) in self.planted.iter().enumerate() {
            if phase_of(p.start_frame) != n_phases - 1 || !first_ids.contains_key(&p.unit) {
                continue;
            }
            returning += 1;
            if id_of_segment
                .get(&i)
                .is_some_and(|id| first_ids[&p.unit].contains(id))
            {
                kept += 1;
            }
        }
        PhaseIdentity {
            recall: matched
                .iter()
                .zip(&planted)
                .map(|(&m, &n)| m as f64 / n.max(1) as f64)
                .collect(),
            returning,
            returning_with_first_id: kept as f64 / returning.max(1) as f64,
            keywords_per_unit: all_ids.values().map(BTreeSet::len).sum::<usize>() as f64
                / self.spec.n_units.max(1) as f64,
            ids,
        }
    }

    /// The planted occurrences as frame spans, for [`crate::metrics::unit_motion_scores`].
    pub fn planted_spans(&self) -> Vec<crate::metrics::Span> {
        self.truth().planted_spans()
    }

    /// The planted bouts: each maximal run of back-to-back occurrences of one unit, as the
    /// indices of its occurrences in [`Synthetic::planted`] (one index: performed once).
    pub fn planted_bouts(&self) -> Vec<std::ops::Range<usize>> {
        let mut bouts: Vec<std::ops::Range<usize>> = Vec::new();
        for (i, p) in self.planted.iter().enumerate() {
            match bouts.last_mut() {
                Some(b)
                    if self.planted[b.end - 1].unit == p.unit
                        && self.planted[b.end - 1].end_frame == p.start_frame =>
                {
                    b.end = i + 1;
                }
                _ => bouts.push(i..i + 1),
            }
        }
        bouts
    }

    /// How bout events find the planted bouts of two repetitions or more: `(bouts, started,
    /// exact)`, the planted bouts, those a `bout_started` overlapping them ends within half a
    /// repetition of their second repetition's end, and those a `bout_ended` overlapping them
    /// counts exactly. `events`: (kind, first frame, one past the last, count) of each.
    pub fn bout_recovery(
        &self,
        events: &[(crate::chunk::EventKind, u64, u64, u32)],
    ) -> (usize, usize, usize) {
        use crate::chunk::EventKind::{BoutEnded, BoutStarted};
        let (mut n, mut started, mut exact) = (0, 0, 0);
        for b in self.planted_bouts().into_iter().filter(|b| b.len() >= 2) {
            n += 1;
            let (first, second) = (&self.planted[b.start], &self.planted[b.start + 1]);
            let last = &self.planted[b.end - 1];
            let half = (first.end_frame - first.start_frame) / 2;
            let overlaps = |a: u64, e: u64| a < last.end_frame && e > first.start_frame;
            started += usize::from(events.iter().any(|&(k, a, e, _)| {
                k == BoutStarted && overlaps(a, e) && e <= second.end_frame + half
            }));
            exact +=
                usize::from(events.iter().any(|&(k, a, e, c)| {
                    k == BoutEnded && overlaps(a, e) && c as usize == b.len()
                }));
        }
        (n, started, exact)
    }

    /// The ground truth (spec, units, planted occurrences).
    pub fn truth(&self) -> Truth {
        Truth {
            spec: self.spec.clone(),
            units: self.units.clone(),
            planted: self.planted.clone(),
        }
    }

    /// Writes the frames as CSV (a header row, 5 decimals) readable by [`Recording::read`].
    pub fn write_csv(&self, out: &mut impl Write) -> std::io::Result<()> {
        let names: Vec<String> = (0..self.spec.n_channels)
            .map(|c| format!("ch{c}"))
            .collect();
        writeln!(out, "{}", names.join(","))?;
        let mut line = String::new();
        for t in 0..self.recording.n_frames() {
            line.clear();
            for (c, v) in self.recording.frame(t).iter().enumerate() {
                if c > 0 {
                    line.push(',');
                }
                line.push_str(&format!("{v:.5}"));
            }
            writeln!(out, "{line}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_recording_and_planted_spans_follow_the_units() {
        let spec = SynthSpec::default();
        let (a, b) = (Synthetic::generate(&spec), Synthetic::generate(&spec));
        assert_eq!(a.recording, b.recording);
        assert_eq!(a.recording.n_frames(), spec.n_frames);
        let c = Synthetic::generate(&SynthSpec {
            seed: 8,
            ..spec.clone()
        });
        assert_ne!(a.recording.values, c.recording.values);
        assert!(a.planted.len() >= 15, "{}", a.planted.len());
        for p in &a.planted {
            // The labels inside a planted span, runs collapsed, are exactly the unit's letters.
            let mut letters: Vec<u32> =
                a.labels[p.start_frame as usize..p.end_frame as usize].to_vec();
            letters.dedup();
            assert_eq!(letters, a.units[p.unit]);
            let len = (p.end_frame - p.start_frame) as usize;
            assert!(len >= spec.letters_per_unit * spec.min_letter_frames);
            assert!(len <= spec.letters_per_unit * spec.max_letter_frames);
        }
        for w in a.planted.windows(2) {
            assert!(
                w[0].end_frame < w[1].start_frame,
                "a filler separates occurrences"
            );
        }
        // Every unit is planted more than once.
        for u in 0..spec.n_units {
            assert!(a.planted.iter().filter(|p| p.unit == u).count() >= 2);
        }
    }

    #[test]
    fn csv_round_trips_through_the_reader() {
        let spec = SynthSpec {
            n_frames: 300,
            ..SynthSpec::default()
        };
        let s = Synthetic::generate(&spec);
        let mut buf = Vec::new();
        s.write_csv(&mut buf).unwrap();
        let r = crate::formats::parse_csv(std::str::from_utf8(&buf).unwrap(), "x.csv".as_ref())
            .unwrap();
        assert_eq!(r.n_frames(), 300);
        assert_eq!(r.n_dims, spec.n_channels);
        for (x, y) in r.values.iter().zip(&s.recording.values) {
            assert!((x - y).abs() <= 5e-6);
        }
    }

    #[test]
    fn the_bundled_recording_is_what_the_generator_writes() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/data/");
        let s = Synthetic::generate(&SynthSpec::default());
        let mut csv = Vec::new();
        s.write_csv(&mut csv).unwrap();
        let bundled = std::fs::read(format!("{dir}synthetic_units.csv")).unwrap();
        assert!(
            csv == bundled,
            "examples/data/synthetic_units.csv differs from seed 7"
        );
        let truth: Truth = serde_json::from_str(
            &std::fs::read_to_string(format!("{dir}synthetic_units.truth.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(truth, s.truth());
    }
}
