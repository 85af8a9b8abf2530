//! The step-up search of `articulate bench` for the largest sustained stream count, and the
//! ring-growth test it applies to each count probed; the phase that drives the daemon is
//! `streams_sustained` in `phases.rs`, see docs/performance.md.

use serde::{Deserialize, Serialize};

/// A step-up plan that cannot make progress.
#[derive(Debug, thiserror::Error)]
#[error(
    "step-up plan needs 1 <= start <= max and factor > 1, got start {start}, max {max}, factor {factor}"
)]
pub struct PlanError {
    /// First count tried.
    pub start: usize,
    /// Largest count tried.
    pub max: usize,
    /// Growth factor.
    pub factor: f64,
}

/// How the stream count is stepped up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPlan {
    /// First count tried.
    pub start: usize,
    /// Each passing count is followed by `ceil(n * factor)` (at least n + 1).
    pub factor: f64,
    /// Never more than this.
    pub max: usize,
    /// After the first failure, bisect between the last pass and the failure until they are
    /// this close.
    pub resolution: usize,
}

/// What the step-up found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepOutcome {
    /// The largest count that passed (0 if even `start` failed).
    pub sustained: usize,
    /// Every count probed, in order, with its verdict.
    pub probes: Vec<(usize, bool)>,
}

/// Steps the count up from `plan.start` by `plan.factor` while `probe(n)` passes, then bisects
/// between the last pass and the first failure down to `plan.resolution`.
///
/// `probe` must be monotone for the answer to mean "largest sustained count" (passing at n
/// implies passing below n); the bisection assumes it.
pub fn step_up<E>(
    plan: StepPlan,
    mut probe: impl FnMut(usize) -> Result<bool, E>,
) -> Result<Result<StepOutcome, PlanError>, E> {
    if plan.start == 0 || plan.start > plan.max || plan.factor.is_nan() || plan.factor <= 1.0 {
        return Ok(Err(PlanError {
            start: plan.start,
            max: plan.max,
            factor: plan.factor,
        }));
    }
    let mut probes = Vec::new();
    let mut last_ok = 0;
    let mut first_fail = None;
    let mut n = plan.start;
    loop {
        let ok = probe(n)?;
        probes.push((n, ok));
        if !ok {
            first_fail = Some(n);
            break;
        }
        last_ok = n;
        if n >= plan.max {
            break;
        }
        n = ((n as f64 * plan.factor).ceil() as usize)
            .max(n + 1)
            .min(plan.max);
    }
    if let Some(mut fail) = first_fail {
        while fail - last_ok > plan.resolution.max(1) {
            let mid = last_ok + (fail - last_ok) / 2;
            let ok = probe(mid)?;
            probes.push((mid, ok));
            if ok {
                last_ok = mid;
            } else {
                fail = mid;
            }
        }
    }
    Ok(Ok(StepOutcome {
        sustained: last_ok,
        probes,
    }))
}

/// Least-squares slope of `(t, y)` samples (0 with fewer than two distinct times).
pub fn slope(samples: &[(f64, f64)]) -> f64 {
    let n = samples.len() as f64;
    if samples.len() < 2 {
        return 0.0;
    }
    let (mt, my) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, y)| (a + t / n, b + y / n));
    let (mut sty, mut stt) = (0.0, 0.0);
    for (t, y) in samples {
        sty += (t - mt) * (y - my);
        stt += (t - mt) * (t - mt);
    }
    if stt == 0.0 { 0.0 } else { sty / stt }
}

/// Least fraction of the nominal frame rate that must actually have been offered.
pub const MIN_OFFERED: f64 = 0.98;

/// The verdict on one measured interval of a stream count: `backlog` samples are (seconds,
/// frames waiting in all rings), `dropped` the frames dropped from full rings meanwhile,
/// `offered` the fraction of the nominal rate the publisher achieved.
///
/// Sustained when the publisher kept up (>= [`MIN_OFFERED`]; on a saturated machine it falls
/// behind and the daemon would look faster than it is), nothing was dropped and the backlog did
/// not grow by more than `margin_frames` over the interval (its fitted slope times its length);
/// a tick's worth of frames per stream is a natural margin, since frames wait while their
/// stream's tick runs.
pub fn sustained(backlog: &[(f64, f64)], dropped: u64, margin_frames: f64, offered: f64) -> bool {
    if dropped > 0 || offered.is_nan() || offered < MIN_OFFERED {
        return false;
    }
    let span = match (backlog.first(), backlog.last()) {
        (Some(a), Some(b)) => b.0 - a.0,
        _ => return false,
    };
    slope(backlog) * span <= margin_frames
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::convert::Infallible;

    fn plan(start: usize, max: usize) -> StepPlan {
        StepPlan {
            start,
            factor: 1.5,
            max,
            resolution: 1,
        }
    }

    fn run(p: StepPlan, capacity: usize) -> StepOutcome {
        step_up::<Infallible>(p, |n| Ok(n <= capacity))
            .unwrap()
            .unwrap()
    }

    #[test]
    fn step_up_finds_the_exact_capacity_for_every_threshold() {
        for capacity in 0..60 {
            let out = run(plan(4, 100), capacity);
            // Below the start the bisection still finds it.
            assert_eq!(
                out.sustained, capacity,
                "capacity {capacity}: {:?}",
                out.probes
            );
            assert!(out.probes.iter().all(|&(n, ok)| ok == (n <= capacity)));
        }
    }

    #[test]
    fn step_up_grows_geometrically_and_stops_at_max() {
        let out = run(plan(4, 20), 1000);
        let ns: Vec<usize> = out.probes.iter().map(|p| p.0).collect();
        assert_eq!(ns, [4, 6, 9, 14, 20]);
        assert_eq!(out.sustained, 20);
    }

    #[test]
    fn step_up_with_coarse_resolution_stops_bisecting_early() {
        let p = StepPlan {
            resolution: 8,
            ..plan(10, 1000)
        };
        let out = step_up::<Infallible>(p, |n| Ok(n <= 37)).unwrap().unwrap();
        // 10, 15, 23, 35 pass, 53 fails; bisect 44 (fail), 39 (fail), stop at gap 4 <= 8.
        assert!(out.sustained <= 37 && 37 - out.sustained < 8, "{out:?}");
    }

    #[test]
    fn step_up_rejects_plans_that_cannot_progress_and_passes_probe_errors_through() {
        assert!(
            step_up::<Infallible>(plan(0, 5), |_| Ok(true))
                .unwrap()
                .is_err()
        );
        let p = StepPlan {
            factor: 1.0,
            ..plan(1, 5)
        };
        assert!(step_up::<Infallible>(p, |_| Ok(true)).unwrap().is_err());
        let r = step_up(plan(1, 5), |n| if n == 2 { Err("boom") } else { Ok(true) });
        assert_eq!(r.unwrap_err(), "boom");
    }

    #[test]
    fn slope_of_lines_and_noise() {
        let line: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 3.0 * i as f64 + 7.0)).collect();
        assert!((slope(&line) - 3.0).abs() < 1e-12);
        // A sawtooth (frames waiting while a tick runs) has no trend.
        let saw: Vec<(f64, f64)> = (0..100).map(|i| (i as f64, (i % 6) as f64)).collect();
        assert!(slope(&saw).abs() < 0.01);
        assert_eq!(slope(&[(1.0, 5.0)]), 0.0);
        assert_eq!(slope(&[(1.0, 5.0), (1.0, 9.0)]), 0.0);
    }

    #[test]
    fn sustained_needs_the_load_offered_no_drops_and_no_growth_beyond_the_margin() {
        let flat: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64 * 0.5, (i % 3) as f64 * 10.0))
            .collect();
        assert!(sustained(&flat, 0, 60.0, 1.0));
        assert!(!sustained(&flat, 0, 60.0, 0.9));
        assert!(!sustained(&flat, 0, 60.0, f64::NAN));
        assert!(!sustained(&flat, 1, 60.0, 1.0));
        let growing: Vec<(f64, f64)> = (0..20).map(|i| (i as f64 * 0.5, i as f64 * 20.0)).collect();
        assert!(!sustained(&growing, 0, 60.0, 1.0));
        assert!(sustained(&growing, 0, 1000.0, 1.0));
        assert!(!sustained(&[], 0, 60.0, 1.0));
    }
}
