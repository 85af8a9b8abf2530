//! Dormant states: a sweep's backward pass and forward draws without the states that no frame
//! can reach (docs/model.md, "Dormant states").
//!
//! In the weak limit most of the L states hold no frames once the chain has settled: a state
//! without frames has a tiny β_j, so every π_k(j) is a Dirichlet draw with a tiny parameter
//! (often below 1e-100, or 0 in f64), and its θ_j is a draw from the broad prior. Such a state
//! still costs the pass its emission row entry, its exp and its share of every message step in
//! every frame: at L = 50 on a chain with 8 motions, 42 of the 50 columns.
//!
//! A sweep leaves out the states with no frames whose weighted peaks P_j e^{c_j} ([`LeftOut`])
//! sum to below what the last sweep's passes could absorb (their smallest slack, [`crate::model::messages::MessageWorkspace::slack`], less
//! [`MARGIN`] nats), runs each sequence's pass and draw over the kept states, and keeps them
//! only when the pass's own bound shows that the left-out states could not have moved any
//! message entry or any draw by more than [`crate::model::messages::SPARSE_TOLERANCE`]
//! relative, the rounding of a dense message step. Otherwise the sequence's pass is run again
//! with every state, so the chain is that of the full model either way (to within the
//! tolerance the sparse message steps already allow). A state is never left out when it has
//! frames or is the state a stream's window continues from.

use super::StickyHdpHmm;
use crate::model::aligned::AlignedVec;
use crate::model::baum_welch::ln_sum_exp;
use crate::model::emission::{EmissionTable, padded};
use crate::model::messages::{LeftOut, backward, sample_forward};
use rand::Rng;

/// How far below the last sweep's smallest slack (nats) the left-out mass must lie: the slack
/// moves between sweeps with the parameters (by up to ~10 nats on the peer's chains), and a
/// pass whose bound fails is run twice.
pub const MARGIN: f64 = 10.0;

/// The most sweeps a slack measurement is used for before a sweep that leaves nothing out
/// measures it again (sweeps that leave states out measure it every time).
pub const REMEASURE: u32 = 16;

/// What a sweep does with the states that hold no frames.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// Every state in the pass, nothing measured (every state has frames, or leaving states out
    /// is off).
    Plain,
    /// Every state in the pass, its slack measured for the next sweep (`ln_peak`: that of the
    /// states with no frames).
    Measure(f64),
    /// The kept states only, with these left out.
    Compact(LeftOut),
}

/// The model without its dormant states, rebuilt every sweep, and what the passes measured.
#[derive(Debug, Clone)]
pub(super) struct Dormant {
    /// Whether sweeps may leave states out (tests compare a chain with every state in).
    pub enabled: bool,
    mode: Mode,
    /// The kept states, ascending.
    keep: Vec<u32>,
    /// Whether each state is left out this sweep.
    out: Vec<bool>,
    /// ln P_j + c_j per state (scratch), and the left-out states sorted by it.
    weight: Vec<f64>,
    order: Vec<u32>,
    /// The kept states' emission table, π (row-major), π transposed and π₀ (padded to the
    /// table's width), ln π₀, and the row of π and ln π of the state a window continues from.
    table: Option<EmissionTable>,
    pi: AlignedVec,
    pi_t: AlignedVec,
    pi0: Vec<f64>,
    ln_pi0: Vec<f64>,
    ln_init: Vec<f64>,
    /// The smallest slack the last sweep's passes measured (NaN before any).
    slack: f64,
    /// The smallest slack this sweep's passes have measured so far.
    least: f64,
    /// Sweeps since `slack` was measured.
    age: u32,
    /// Passes over the kept states that held, and those run again with every state.
    passes: [u64; 2],
}

impl Default for Dormant {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: Mode::Plain,
            keep: Vec::new(),
            out: Vec::new(),
            weight: Vec::new(),
            order: Vec::new(),
            table: None,
            pi: AlignedVec::default(),
            pi_t: AlignedVec::default(),
            pi0: Vec::new(),
            ln_pi0: Vec::new(),
            ln_init: Vec::new(),
            slack: f64::NAN,
            least: f64::INFINITY,
            age: 0,
            passes: [0; 2],
        }
    }
}

impl StickyHdpHmm {
    /// Passes over the kept states that held, and those run again with every state, since the
    /// model was made.
    pub fn dormant_passes(&self) -> (u64, u64) {
        (self.dormant.passes[0], self.dormant.passes[1])
    }

    /// Whether sweeps may leave dormant states out of their passes (on by default; off, every
    /// pass runs over all L states).
    pub fn set_leave_out_dormant(&mut self, on: bool) {
        self.dormant.enabled = on;
    }

    /// Chooses this sweep's left-out states and builds the model without them; `pred` is the
    /// state the first sequence continues from (a stream's window), never left out.
    pub(super) fn plan_dormant(&mut self, pred: Option<usize>) {
        let (l, p) = (self.n_states, self.n_pad);
        let dm = &mut self.dormant;
        // A pass that could not bound its states measured −∞: the next sweep measures again.
        if dm.least < f64::INFINITY {
            dm.slack = dm.least;
            dm.age = 0;
        } else {
            dm.age = dm.age.saturating_add(1);
        }
        dm.least = f64::INFINITY;
        dm.mode = Mode::Plain;
        dm.out.clear();
        dm.out
            .extend((0..l).map(|k| self.stats[k].n == 0.0 && Some(k) != pred));
        let idle = dm.out.iter().filter(|&&o| o).count();
        if !dm.enabled || idle == 0 || idle == l {
            return;
        }
        let peaks = self.table.peaks();
        // The largest peak of the states marked out.
        let peak_out = |out: &[bool]| {
            (0..l)
                .filter(|&k| out[k])
                .map(|k| peaks[k])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let ln_peak = peak_out(&dm.out);
        // A pass that measures without leaving states out costs the bound's bookkeeping for
        // nothing, so a full sweep measures only when the slack is unknown or old.
        let measure = if dm.slack.is_finite() && dm.age < REMEASURE {
            Mode::Plain
        } else {
            Mode::Measure(ln_peak)
        };
        dm.mode = measure;
        if !dm.slack.is_finite() {
            return;
        }
        let theta = dm.slack - MARGIN;
        dm.weight.resize(l, f64::NEG_INFINITY);
        let ln_mass = loop {
            // P_j over the kept states and π₀; it only grows as states are put back.
            for j in (0..l).filter(|&j| dm.out[j]) {
                let mut pj = self.pi0[j];
                for k in (0..l).filter(|&k| !dm.out[k]) {
                    pj = pj.max(self.pi[k * p + j]);
                }
                dm.weight[j] = pj.ln() + peaks[j];
            }
            let left = || (0..l).filter(|&j| dm.out[j]).map(|j| dm.weight[j]);
            let ln_mass = ln_sum_exp(left());
            // NaN weights fail the test and put every state back.
            if ln_mass <= theta || left().next().is_none() {
                break ln_mass;
            }
            // Keep out the most states whose weights sum to at most θ, lightest first.
            dm.order.clear();
            dm.order
                .extend((0..l as u32).filter(|&j| dm.out[j as usize]));
            let weight = &dm.weight;
            dm.order
                .sort_by(|&a, &b| weight[a as usize].total_cmp(&weight[b as usize]));
            let mut sum = f64::NEG_INFINITY;
            for &j in &dm.order {
                let w = dm.weight[j as usize];
                let next = ln_sum_exp([sum, w].into_iter());
                if next <= theta {
                    sum = next;
                } else {
                    dm.out[j as usize] = false;
                }
            }
        };
        let kept = dm.out.iter().filter(|&&o| !o).count();
        // Worth it only when it saves a 4-lane block of the kernels.
        if kept.div_ceil(4) >= l.div_ceil(4) {
            return;
        }
        let ln_peak = peak_out(&dm.out);
        dm.mode = Mode::Compact(LeftOut { ln_mass, ln_peak });
        dm.keep.clear();
        dm.keep
            .extend((0..l as u32).filter(|&k| !dm.out[k as usize]));
        let kp = padded(kept);
        if dm.pi.len() != kp * kp {
            dm.pi = AlignedVec::zeros(kp * kp);
            dm.pi_t = AlignedVec::zeros(kp * kp);
            dm.pi0 = vec![0.0; kp];
        } else {
            // The padding of fewer kept states than last sweep's must be zero again.
            dm.pi.fill(0.0);
            dm.pi_t.fill(0.0);
            dm.pi0.fill(0.0);
        }
        dm.ln_pi0.resize(kept, 0.0);
        dm.ln_init.resize(kept, 0.0);
        for (a, &j) in dm.keep.iter().enumerate() {
            let j = j as usize;
            for (b, &k) in dm.keep.iter().enumerate() {
                let v = self.pi[j * p + k as usize];
                dm.pi[a * kp + b] = v;
                dm.pi_t[b * kp + a] = v;
            }
            dm.pi0[a] = self.pi0[j];
            dm.ln_pi0[a] = self.ln_pi0[j];
            if let Some(c) = pred {
                dm.ln_init[a] = self.ln_pi[c * l + j];
            }
        }
        let table = dm
            .table
            .get_or_insert_with(|| EmissionTable::new(self.n_dims, 1));
        self.table.gather_into(&dm.keep, table);
    }

    /// One sequence's backward pass and forward draw of its emitting frames' labels `z`
    /// (continuing from state `pred` when given), over the kept states when this sweep left
    /// some out and the pass's bound holds, else over every state; returns ln p(y | π, θ).
    pub(super) fn draw_labels<R: Rng + ?Sized>(
        &mut self,
        data: &[f64],
        z: &mut [u32],
        pred: Option<usize>,
        rng: &mut R,
    ) -> f64 {
        let (d, l, p) = (self.n_dims, self.n_states, self.n_pad);
        let dm = &mut self.dormant;
        let ln_peak = match dm.mode {
            Mode::Plain => None,
            Mode::Measure(peak) => Some(peak),
            Mode::Compact(lo) => {
                let table = dm.table.as_ref().expect("a kept states' table");
                let (k, kp) = (dm.keep.len(), table.n_pad());
                self.msg.set_left_out(Some(lo));
                let ln_scale = backward(table, &dm.pi_t, data, d, &mut self.msg);
                let (init, ln_init) = match pred {
                    Some(c) => {
                        // pred is never left out: its place among the kept states.
                        let a = dm.keep.partition_point(|&k| (k as usize) < c);
                        (&dm.pi[a * kp..(a + 1) * kp], &dm.ln_init[..])
                    }
                    None => (&dm.pi0[..], &dm.ln_pi0[..]),
                };
                let slack = self.msg.slack(init, kp);
                dm.least = dm.least.min(slack);
                if lo.ln_mass <= slack {
                    dm.passes[0] += 1;
                    let ln_lik =
                        sample_forward(&dm.pi, init, ln_init, ln_scale, k, kp, &self.msg, z, rng);
                    for zt in z.iter_mut() {
                        *zt = dm.keep[*zt as usize];
                    }
                    self.msg.set_left_out(None);
                    return ln_lik;
                }
                dm.passes[1] += 1;
                Some(lo.ln_peak)
            }
        };
        let measure = ln_peak.map(|ln_peak| LeftOut {
            ln_mass: f64::NEG_INFINITY,
            ln_peak,
        });
        self.msg.set_left_out(measure);
        let ln_scale = backward(&self.table, &self.pi_t, data, d, &mut self.msg);
        let (init, ln_init) = match pred {
            Some(c) => (
                &self.pi[c * p..(c + 1) * p],
                &self.ln_pi[c * l..(c + 1) * l],
            ),
            None => (&self.pi0[..], &self.ln_pi0[..]),
        };
        if measure.is_some() {
            let slack = self.msg.slack(init, p);
            dm.least = dm.least.min(slack);
        }
        self.msg.set_left_out(None);
        sample_forward(&self.pi, init, ln_init, ln_scale, l, p, &self.msg, z, rng)
    }
}
