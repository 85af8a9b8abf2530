//! The rolling posterior's memory: what the frames that left a stream's sliding window still
//! contribute to the posterior (docs/model.md, "Memory beyond the window").
//!
//! A frame leaves the window with its label fixed (streaming Gibbs with fixed past
//! assignments). Its contribution is kept as sufficient statistics per state:
//!
//! - emission statistics `n_k, Σ y, Σ y yᵀ` of the evicted frames labelled k;
//! - transition counts `n_jk` between consecutive evicted frames, and the initial count of the
//!   stream's first frame;
//! - the Chinese-restaurant seating of those customers: when the customer j → k leaves the
//!   window it is seated once, given the customers of (j, k) already in memory, at a new table
//!   with probability `c / (n_jk + c)`, `c = αβ_k + κ δ_jk`, and a new table of restaurant j
//!   serving dish j is an override with probability `ρ / (ρ + β_j (1 − ρ))`. The table counts
//!   `m_jk` and overrides `w_j` of memory are then fixed like its labels, and the window's
//!   customers are seated after them (see [`crt_after`](super::hyper::crt_after)).
//!
//! The sampler adds memory to every conditional: θ_k given window + memory statistics, π_j
//! given window + memory transition counts, β given window + memory informative tables m̄.
//!
//! **Decay.** Every statistic is multiplied by `2^(−Δt / h)` as the stream advances Δt seconds
//! of frames (`h = window.memory_half_life_s`): a power prior that weighs an evicted frame by
//! `2^(−age / h)`. Under a tempered likelihood the conjugate conditionals keep their form with
//! fractional counts (θ_k and π_j exactly); the fixed tables decay with their customers. A
//! stream that runs for days keeps at most `h · rate / ln 2` frames' worth of memory and follows
//! a drifting motion.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::ModelError;
use super::hyper::override_probability;
use super::niw::SuffStats;
use crate::frame::FrameIndex;

/// The memory of one stream's model (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Memory {
    n_states: usize,
    n_dims: usize,
    /// Emission statistics of the evicted frames per state (symmetric Σ y yᵀ).
    stats: Vec<SuffStats>,
    counts: Counts,
}

/// Memory's customers and tables, and the label of the newest evicted frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// n_jk between evicted frames, L × L row-major.
    pub n_trans: Vec<f64>,
    /// m_jk, the tables of those customers.
    pub m_tables: Vec<f64>,
    /// w_j, the override tables among m_jj.
    pub w_override: Vec<f64>,
    /// Initial-state customers (the stream's first frame).
    pub n_init: Vec<f64>,
    /// Their tables.
    pub m_init: Vec<f64>,
    /// The label of the newest evicted frame: the predecessor of the window's first frame.
    pub last: Option<u32>,
}

impl Memory {
    /// Empty memory for `n_states` states of dimension `n_dims`.
    pub fn new(n_states: usize, n_dims: usize) -> Self {
        Self {
            n_states,
            n_dims,
            stats: vec![SuffStats::new(n_dims); n_states],
            counts: Counts {
                n_trans: vec![0.0; n_states * n_states],
                m_tables: vec![0.0; n_states * n_states],
                w_override: vec![0.0; n_states],
                n_init: vec![0.0; n_states],
                m_init: vec![0.0; n_states],
                last: None,
            },
        }
    }

    /// L.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// The label of the newest evicted frame, if a frame was evicted.
    pub fn last(&self) -> Option<u32> {
        self.counts.last
    }

    /// The emission statistics of state k.
    pub fn stats(&self, k: usize) -> &SuffStats {
        &self.stats[k]
    }

    /// n_jk between evicted frames, L × L row-major.
    pub fn transitions(&self) -> &[f64] {
        &self.counts.n_trans
    }

    /// Initial-state counts.
    pub fn initial(&self) -> &[f64] {
        &self.counts.n_init
    }

    /// The (decayed) number of evicted frames labelled k.
    pub fn mass(&self, k: usize) -> f64 {
        self.stats[k].n
    }

    /// The (decayed) number of evicted frames.
    pub fn total_mass(&self) -> f64 {
        self.stats.iter().map(|s| s.n).sum()
    }

    /// Adds the evicted frame `y` with its label `z`: its emission statistics, the transition
    /// from the previously evicted frame (or the initial count) and that customer's seating under
    /// the current α, β, κ.
    pub fn absorb<R: Rng + ?Sized>(
        &mut self,
        y: &[f64],
        z: u32,
        (alpha, beta, kappa): (f64, &[f64], f64),
        rng: &mut R,
    ) {
        let (l, k) = (self.n_states, z as usize);
        debug_assert!(k < l && y.len() == self.n_dims);
        add_symmetric(&mut self.stats[k], y);
        match self.counts.last {
            Some(j) => {
                let j = j as usize;
                let c = (alpha * beta[k] + if j == k { kappa } else { 0.0 }).max(f64::MIN_POSITIVE);
                let n = self.counts.n_trans[j * l + k];
                if rng.random::<f64>() * (n + c) < c {
                    self.counts.m_tables[j * l + k] += 1.0;
                    if j == k && rng.random::<f64>() < override_probability(alpha, kappa, beta[j]) {
                        self.counts.w_override[j] += 1.0;
                    }
                }
                self.counts.n_trans[j * l + k] += 1.0;
            }
            None => {
                let c = (alpha * beta[k]).max(f64::MIN_POSITIVE);
                if rng.random::<f64>() * (self.counts.n_init[k] + c) < c {
                    self.counts.m_init[k] += 1.0;
                }
                self.counts.n_init[k] += 1.0;
            }
        }
        self.counts.last = Some(z);
    }

    /// Ends a sequence: the next absorbed frame starts a new one (an initial state, not a
    /// transition from this sequence's last frame).
    pub fn end_sequence(&mut self) {
        self.counts.last = None;
    }

    /// Multiplies every count and statistic by `factor` (in (0, 1]).
    pub fn decay(&mut self, factor: f64) {
        if factor == 1.0 {
            return;
        }
        for s in &mut self.stats {
            s.scale(factor);
        }
        for v in [
            &mut self.counts.n_trans,
            &mut self.counts.m_tables,
            &mut self.counts.w_override,
            &mut self.counts.n_init,
            &mut self.counts.m_init,
        ] {
            v.iter_mut().for_each(|x| *x *= factor);
        }
    }

    /// Forgets state k: its statistics and every count into or out of it.
    pub fn forget(&mut self, k: usize) {
        let l = self.n_states;
        self.stats[k].clear();
        for j in 0..l {
            for idx in [j * l + k, k * l + j] {
                self.counts.n_trans[idx] = 0.0;
                self.counts.m_tables[idx] = 0.0;
            }
        }
        self.counts.w_override[k] = 0.0;
        self.counts.n_init[k] = 0.0;
        self.counts.m_init[k] = 0.0;
    }

    /// Adds memory's transition counts of row j to `out` (π_j's Dirichlet parameters), or the
    /// initial counts with `j = None`.
    pub fn add_transition_counts(&self, j: Option<usize>, out: &mut [f64]) {
        let l = self.n_states;
        let row = match j {
            Some(j) => &self.counts.n_trans[j * l..(j + 1) * l],
            None => &self.counts.n_init[..],
        };
        for (o, n) in out.iter_mut().zip(row) {
            *o += n;
        }
    }

    /// m̄_k of memory: Σ_j m_jk − w_k + the initial tables of k (β's conditional).
    pub fn informative_tables(&self, k: usize) -> f64 {
        let l = self.n_states;
        let m: f64 = (0..l).map(|j| self.counts.m_tables[j * l + k]).sum();
        (m - self.counts.w_override[k] + self.counts.m_init[k]).max(0.0)
    }

    /// Memory's tables and overrides in total (the hyperparameter step).
    pub fn total_tables(&self) -> (f64, f64) {
        (
            self.counts.m_tables.iter().sum::<f64>() + self.counts.m_init.iter().sum::<f64>(),
            self.counts.w_override.iter().sum(),
        )
    }

    /// Memory's customers of restaurant j (the hyperparameter step).
    pub fn customers(&self, j: usize) -> f64 {
        let l = self.n_states;
        self.counts.n_trans[j * l..(j + 1) * l].iter().sum()
    }

    /// The saved form of this memory.
    pub fn snapshot(&self) -> MemorySnapshot {
        MemorySnapshot {
            n: self.stats.iter().map(|s| s.n).collect(),
            sum: self
                .stats
                .iter()
                .map(|s| s.sum.iter().copied().collect())
                .collect(),
            outer: self
                .stats
                .iter()
                .map(|s| s.outer.iter().copied().collect())
                .collect(),
            counts: self.counts.clone(),
        }
    }
}

/// Adds frame y to statistics whose Σ y yᵀ is kept symmetric.
fn add_symmetric(s: &mut SuffStats, y: &[f64]) {
    let d = y.len();
    s.n += 1.0;
    for (a, v) in s.sum.iter_mut().zip(y) {
        *a += v;
    }
    let outer = s.outer.as_mut_slice();
    for (j, &yj) in y.iter().enumerate() {
        for (i, &yi) in y.iter().enumerate() {
            outer[j * d + i] += yi * yj;
        }
    }
}

/// [`Memory`] as saved in a checkpoint or a model file (every value as written, so a round
/// trip restores it bit for bit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemorySnapshot {
    /// n_k per state.
    pub n: Vec<f64>,
    /// Σ y per state.
    pub sum: Vec<Vec<f64>>,
    /// Σ y yᵀ per state, D × D column-major.
    pub outer: Vec<Vec<f64>>,
    /// Customers and tables.
    #[serde(flatten)]
    pub counts: Counts,
}

impl MemorySnapshot {
    /// The memory for a model of `n_states` states of dimension `n_dims`; errors name what does
    /// not fit or is not a valid count.
    pub fn restore(&self, n_states: usize, n_dims: usize) -> Result<Memory, ModelError> {
        let (l, d) = (n_states, n_dims);
        let bad = |what: &str| {
            Err(ModelError::Snapshot {
                message: format!("memory: {what}"),
            })
        };
        let c = &self.counts;
        let sizes_ok = self.n.len() == l
            && self.sum.len() == l
            && self.sum.iter().all(|s| s.len() == d)
            && self.outer.len() == l
            && self.outer.iter().all(|s| s.len() == d * d)
            && c.n_trans.len() == l * l
            && c.m_tables.len() == l * l
            && [&c.w_override, &c.n_init, &c.m_init]
                .iter()
                .all(|v| v.len() == l);
        if !sizes_ok {
            return bad(&format!("not of {l} states of dimension {d}"));
        }
        let counts_ok = [
            &self.n,
            &c.n_trans,
            &c.m_tables,
            &c.w_override,
            &c.n_init,
            &c.m_init,
        ]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite() && *x >= 0.0));
        let stats_ok = self
            .sum
            .iter()
            .chain(&self.outer)
            .flatten()
            .all(|x| x.is_finite());
        if !counts_ok || !stats_ok {
            return bad("a count is negative or a value is not finite");
        }
        if c.last.is_some_and(|z| z as usize >= l) {
            return bad("the last label is not a state");
        }
        Ok(Memory {
            n_states: l,
            n_dims: d,
            stats: (0..l)
                .map(|k| SuffStats {
                    n: self.n[k],
                    sum: DVector::from_column_slice(&self.sum[k]),
                    outer: DMatrix::from_column_slice(d, d, &self.outer[k]),
                })
                .collect(),
            counts: c.clone(),
        })
    }
}

/// The decay factor for `n_frames` frames at `rate_hz` under a half-life of `half_life_s`
/// seconds: `2^(−n / (h · rate))` (1 for an infinite half-life).
pub fn decay_factor(n_frames: FrameIndex, rate_hz: f64, half_life_s: f64) -> f64 {
    if n_frames == 0 || half_life_s.is_infinite() {
        return 1.0;
    }
    (-(n_frames as f64) / (half_life_s * rate_hz)).exp2()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    fn filled(seed: u64) -> Memory {
        let mut rng = seeded(seed);
        let mut m = Memory::new(4, 2);
        let beta = [0.4, 0.3, 0.2, 0.1];
        for t in 0..300u32 {
            let z = (t / 25) % 4;
            let y = [f64::from(t).sin() + f64::from(z), f64::from(t) * 0.01];
            m.absorb(&y, z, (1.0, &beta, 5.0), &mut rng);
        }
        m
    }

    #[test]
    fn decay_halves_every_count_at_one_half_life() {
        let mut m = filled(1);
        let before = m.clone();
        // One half-life at 32 Hz with a 60 s half-life: 1920 frames, applied in 320 ticks of 6.
        let rate = 32.0;
        for _ in 0..320 {
            m.decay(decay_factor(6, rate, 60.0));
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
        for k in 0..4 {
            assert!(close(m.mass(k), before.mass(k) / 2.0), "state {k}");
            for (a, b) in m.stats(k).outer.iter().zip(before.stats(k).outer.iter()) {
                assert!(close(*a, b / 2.0));
            }
            assert!(close(
                m.informative_tables(k),
                before.informative_tables(k) / 2.0
            ));
        }
        for (a, b) in m.transitions().iter().zip(before.transitions()) {
            assert!(close(*a, b / 2.0));
        }
        assert_eq!(decay_factor(100, 60.0, f64::INFINITY), 1.0);
    }

    #[test]
    fn absorbed_statistics_are_the_frames_statistics() {
        let m = filled(2);
        // 300 frames, runs of 25: 75 per state; 299 transitions, 11 of them between states.
        assert_eq!(m.total_mass(), 300.0);
        assert_eq!(m.mass(0), 75.0);
        let switches: f64 = (0..4)
            .flat_map(|j| (0..4).filter(move |&k| k != j).map(move |k| j * 4 + k))
            .map(|i| m.transitions()[i])
            .sum();
        assert_eq!(switches, 11.0);
        assert_eq!(m.initial().iter().sum::<f64>(), 1.0);
        assert_eq!(m.last(), Some(3));
        // Tables: at least one per (j, k) with customers, never more than customers.
        for i in 0..16 {
            let n = m.transitions()[i];
            assert!(m.counts.m_tables[i] <= n && (n == 0.0 || m.counts.m_tables[i] >= 1.0));
        }
        let mut expected = SuffStats::new(2);
        for t in 0..300u32 {
            if (t / 25) % 4 == 1 {
                expected.add(&[f64::from(t).sin() + 1.0, f64::from(t) * 0.01]);
            }
        }
        expected.symmetrize();
        assert_eq!(m.stats(1).n, expected.n);
        assert!((m.stats(1).outer.clone() - expected.outer).abs().max() < 1e-9);
    }

    #[test]
    fn forget_clears_a_state_and_snapshot_round_trips() {
        let mut m = filled(3);
        m.forget(2);
        assert_eq!(m.mass(2), 0.0);
        assert_eq!(m.informative_tables(2), 0.0);
        assert!((0..4).all(|j| m.transitions()[j * 4 + 2] == 0.0 && m.transitions()[8 + j] == 0.0));
        m.decay(0.3);
        let json = serde_json::to_string(&m.snapshot()).unwrap();
        let back: MemorySnapshot = serde_json::from_str(&json).unwrap();
        assert_eq!(back.restore(4, 2).unwrap(), m);
        assert!(back.restore(5, 2).is_err());
        let mut bad = back.clone();
        bad.n[0] = -1.0;
        assert!(bad.restore(4, 2).is_err());
    }
}
