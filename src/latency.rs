//! Latency histograms (hdrhistogram) and their percentile summaries.
//!
//! Used by the daemon's optional latency hook (`daemon.latency_stats`: ingest accept time and
//! event emission time against the frames' capture timestamps, written with the counters) and by
//! `articulate bench`. Values are recorded in nanoseconds with 3 significant digits (0.1 %
//! resolution) from 1 ns to 1 hour; larger values are clamped to the top.

use std::sync::Mutex;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest recordable value, ns (1 hour).
const MAX_NS: u64 = 3_600_000_000_000;

/// Percentiles of a latency distribution, in the unit named by the field that holds it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Samples recorded.
    pub n: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest sample.
    pub max: f64,
}

/// A histogram of nanosecond latencies.
#[derive(Debug, Clone)]
pub struct Latency {
    hist: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    /// Empty.
    pub fn new() -> Self {
        Self {
            hist: Histogram::new_with_bounds(1, MAX_NS, 3).expect("static bounds are valid"),
        }
    }

    /// Records one latency in ns (0 counts as 1 ns, beyond an hour as an hour).
    pub fn record_ns(&mut self, ns: u64) {
        self.hist.saturating_record(ns.clamp(1, MAX_NS));
    }

    /// Adds every sample of `other`.
    pub fn merge(&mut self, other: &Latency) {
        // Both have the same bounds, so adding cannot fail.
        let _ = self.hist.add(&other.hist);
    }

    /// Samples recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// The percentiles divided by `unit_ns` (1e3 for µs, 1e6 for ms); `None` when empty.
    pub fn percentiles(&self, unit_ns: f64) -> Option<Percentiles> {
        if self.hist.is_empty() {
            return None;
        }
        let q = |p: f64| self.hist.value_at_quantile(p) as f64 / unit_ns;
        Some(Percentiles {
            n: self.hist.len(),
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: self.hist.max() as f64 / unit_ns,
        })
    }
}

/// A [`Latency`] shared between threads (a short lock per sample).
#[derive(Debug, Default)]
pub struct SharedLatency(Mutex<Latency>);

impl SharedLatency {
    /// Records one latency in ns.
    pub fn record_ns(&self, ns: u64) {
        crate::lock(&self.0).record_ns(ns);
    }

    /// The percentiles in µs; `None` when empty.
    pub fn percentiles_us(&self) -> Option<Percentiles> {
        // Copied under the lock and summarised outside it: the recorder (the ingest thread, per
        // frame) then waits for a copy at most, not for the quantile walks over every bucket.
        let copy = crate::lock(&self.0).clone();
        copy.percentiles(1e3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_uniform_ramp() {
        let mut l = Latency::new();
        for us in 1..=1000u64 {
            l.record_ns(us * 1000);
        }
        let p = l.percentiles(1e3).unwrap();
        assert_eq!(p.n, 1000);
        // 3 significant digits: within 0.1 % of the exact order statistics.
        assert!((p.p50 - 500.0).abs() <= 0.6, "{p:?}");
        assert!((p.p99 - 990.0).abs() <= 1.0, "{p:?}");
        assert!((p.p999 - 999.0).abs() <= 1.0, "{p:?}");
        assert!((p.max - 1000.0).abs() <= 1.0, "{p:?}");
    }

    #[test]
    fn empty_has_no_percentiles_and_merge_adds_samples() {
        let mut a = Latency::new();
        assert!(a.percentiles(1.0).is_none());
        let mut b = Latency::new();
        b.record_ns(0);
        b.record_ns(u64::MAX);
        a.merge(&b);
        let p = a.percentiles(1.0).unwrap();
        assert_eq!(p.n, 2);
        assert_eq!(p.p50, 1.0);
        assert!(p.max >= MAX_NS as f64 * 0.999);
    }
}
