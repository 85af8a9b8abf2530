//! The logic of `articulate bench` that does not need processes: the step-up search for the
//! largest sustained stream count, the ring-growth test it applies, the end-to-end event latency
//! bookkeeping ([`SendLog`]), the report it writes and the daemon's resident set size.
//!
//! The processes themselves (daemon, publishers, subscribers over iceoryx2) are driven by the
//! binary (`src/bin/articulate/bench.rs`); see docs/performance.md.

use serde::{Deserialize, Serialize};

use crate::ipc::UnitMotionEvent;
use crate::latency::{Latency, Percentiles};

/// Errors of the bench's own logic.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A step-up plan that cannot make progress.
    #[error(
        "step-up plan needs 1 <= start <= max and factor > 1, got start {start}, max {max}, factor {factor}"
    )]
    Plan {
        /// First count tried.
        start: usize,
        /// Largest count tried.
        max: usize,
        /// Growth factor.
        factor: f64,
    },
    /// Reading /proc failed.
    #[error("cannot read {path}: {source}")]
    Proc {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// /proc/PID/status without a VmRSS line.
    #[error("{path} has no VmRSS line")]
    NoRss {
        /// The file.
        path: String,
    },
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
) -> Result<Result<StepOutcome, BenchError>, E> {
    if plan.start == 0 || plan.start > plan.max || plan.factor.is_nan() || plan.factor <= 1.0 {
        return Ok(Err(BenchError::Plan {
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

/// The resident set size of process `pid`, KiB (VmRSS of /proc/PID/status).
pub fn rss_kib(pid: u32) -> Result<u64, BenchError> {
    let path = format!("/proc/{pid}/status");
    let text = std::fs::read_to_string(&path).map_err(|source| BenchError::Proc {
        path: path.clone(),
        source,
    })?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .ok_or(BenchError::NoRss { path })
}

/// The send time of every frame of every stream a bench publisher sent, and the end-to-end
/// latencies of the events received for them.
///
/// For an event of stream `s`, decided by the daemon's processing of frame `decided_frame`:
/// - `event`: receive time - send time of frame `decided_frame` (the daemon's own cost, from
///   the deciding frame's send to the subscriber holding the event);
/// - `total`: receive time - send time of frame `end_frame - 1`, the unit motion's last frame
///   (adds the data-dependent settle delay).
///
/// Events that cannot be attributed to a sent frame (an unknown stream, a `decided_frame` not
/// sent yet) are counted, not recorded.
#[derive(Debug, Clone)]
pub struct SendLog {
    sent_ns: Vec<Vec<u64>>,
    event: Latency,
    total: Latency,
    unattributed: u64,
}

impl SendLog {
    /// `n_streams` streams (ids `0..n_streams`) of up to `n_frames` frames each, preallocated so
    /// that logging a send never allocates.
    pub fn new(n_streams: usize, n_frames: usize) -> Self {
        Self {
            sent_ns: (0..n_streams)
                .map(|_| Vec::with_capacity(n_frames))
                .collect(),
            event: Latency::new(),
            total: Latency::new(),
            unattributed: 0,
        }
    }

    /// Logs the send time of the next frame of `stream` (frames of a stream are sent in
    /// sequence order from 0); returns its sequence number.
    ///
    /// # Panics
    /// If `stream` is not below the `n_streams` given to [`SendLog::new`] (a bench bug).
    pub fn sent(&mut self, stream: usize, send_ns: u64) -> u64 {
        let log = &mut self.sent_ns[stream];
        log.push(send_ns);
        log.len() as u64 - 1
    }

    /// Frames of `stream` sent so far (0 for an unknown stream).
    pub fn n_sent(&self, stream: usize) -> u64 {
        self.sent_ns.get(stream).map_or(0, |l| l.len() as u64)
    }

    /// Records event `e`, received at `receive_ns`; false (and counted) if it cannot be
    /// attributed to a sent frame.
    pub fn received(&mut self, e: &UnitMotionEvent, receive_ns: u64) -> bool {
        let Some(log) = self.sent_ns.get(e.stream_id() as usize) else {
            self.unattributed += 1;
            return false;
        };
        let at = |seq: u64| usize::try_from(seq).ok().and_then(|i| log.get(i)).copied();
        match (
            at(e.decided_frame()),
            e.end_frame().checked_sub(1).and_then(at),
        ) {
            (Some(decided), Some(last)) => {
                self.event.record_ns(receive_ns.saturating_sub(decided));
                self.total.record_ns(receive_ns.saturating_sub(last));
                true
            }
            _ => {
                self.unattributed += 1;
                false
            }
        }
    }

    /// Deciding frame sent -> event received (see the type's docs).
    pub fn event(&self) -> &Latency {
        &self.event
    }

    /// Unit motion's last frame sent -> event received.
    pub fn total(&self) -> &Latency {
        &self.total
    }

    /// Events received that could not be attributed to a sent frame.
    pub fn unattributed(&self) -> u64 {
        self.unattributed
    }
}

/// One cell of the sweep grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepCell {
    /// Window length, frames (T).
    pub frames: usize,
    /// Weak-limit truncation L.
    pub truncation: usize,
    /// Reduced dimensions D.
    pub dims: usize,
    /// Mean time of one blocked Gibbs sweep, ms.
    pub ms: f64,
}

/// Resident set size of the daemon during the long replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RssReport {
    /// Simulated seconds of capture replayed in all.
    pub simulated_s: f64,
    /// RSS after the first simulated minute, KiB.
    pub after_first_minute_kib: u64,
    /// RSS at the end, KiB.
    pub after_all_kib: u64,
    /// `after_all / after_first_minute - 1`, percent.
    pub growth_pct: f64,
}

/// The report of one `articulate bench` run (the `--json` output).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// `--quick` run.
    pub quick: bool,
    /// Cores available.
    pub nproc: usize,
    /// CPU model (first "model name" of /proc/cpuinfo).
    pub cpu: String,
    /// 1-minute load average at the start.
    pub load_avg_start: f64,
    /// Raw iceoryx2 frame one-way latency with a WaitSet wake-up, µs.
    pub ipc_one_way_us: Percentiles,
    /// Frame published -> accepted into the daemon's stream ring, µs.
    pub ingest_us: Percentiles,
    /// End to end, ms: the frame whose processing decided a unit motion's event sent -> the
    /// event received by a subscriber (the daemon's own cost, settle delay excluded; see
    /// [`SendLog`]).
    pub event_ms: Percentiles,
    /// End to end, ms: the unit motion's last frame sent -> its event received (includes the
    /// settle delay: `window.settle_s` seconds plus `chunker.settle_letters` letters).
    pub event_total_ms: Percentiles,
    /// Breakdown, ms: the daemon's own hook (`daemon.latency_stats`), deciding frame's send
    /// stamp -> the event handed to its publisher thread.
    pub event_daemon_ms: Percentiles,
    /// Concurrent streams in the event phase.
    pub event_streams: usize,
    /// Length of each of those streams, s of capture.
    pub event_stream_s: f64,
    /// Their rate, frames per second per stream (60 = real time).
    pub event_rate_hz: f64,
    /// Events received that no sent frame explains (expected 0).
    pub event_unattributed: u64,
    /// Concurrent 60 Hz streams carried with the default model config.
    pub streams_sustained: usize,
    /// The step-up's probes.
    pub streams_probes: Vec<(usize, bool)>,
    /// Sweep time over the grid of window length, L and D.
    pub sweep_ms: Vec<SweepCell>,
    /// Daemon RSS, long replay against its first minute.
    pub rss: RssReport,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// The 1-minute load average (/proc/loadavg), 0 when unreadable.
pub fn load_avg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        .unwrap_or(0.0)
}

/// The CPU model from /proc/cpuinfo ("unknown" when unreadable).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("model name"))
                .map(|v| v.trim_start_matches([' ', '\t', ':']).trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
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

    fn event(stream: u32, end_frame: u64, decided_frame: u64) -> UnitMotionEvent {
        let occ = crate::online::Occurrence {
            stream_id: stream,
            keyword_id: 0,
            letters: vec![1, 2],
            start_frame: end_frame - 1,
            end_frame,
            start_ns: 0,
            end_ns: 0,
            decided_frame,
        };
        UnitMotionEvent::new(&occ, 0, 0).unwrap()
    }

    #[test]
    fn send_log_measures_from_the_deciding_and_the_last_frame() {
        let mut log = SendLog::new(2, 4);
        // Stream 0 sends frames 0..3 at 100, 200, 300 ns; stream 1 frame 0 at 50 ns (values
        // below 2048 are exact at 3 significant digits).
        for (i, t) in [100, 200, 300].into_iter().enumerate() {
            assert_eq!(log.sent(0, t), i as u64);
        }
        assert_eq!(log.sent(1, 50), 0);
        assert_eq!((log.n_sent(0), log.n_sent(1), log.n_sent(7)), (3, 1, 0));
        // Last frame 0 (end 1), decided by frame 2: event from 300, total from 100.
        assert!(log.received(&event(0, 1, 2), 350));
        assert!(log.received(&event(1, 1, 0), 90));
        let ev = log.event().percentiles(1.0).unwrap();
        let tot = log.total().percentiles(1.0).unwrap();
        assert_eq!((ev.n, tot.n), (2, 2));
        assert_eq!((ev.p50, ev.max), (40.0, 50.0));
        assert_eq!((tot.p50, tot.max), (40.0, 250.0));
        assert_eq!(log.unattributed(), 0);
    }

    #[test]
    fn send_log_counts_events_it_cannot_attribute() {
        let mut log = SendLog::new(1, 2);
        log.sent(0, 10);
        log.sent(0, 20);
        // Decided by a frame not sent (a shutdown flush would name one), an unknown stream.
        assert!(!log.received(&event(0, 1, 2), 30));
        assert!(!log.received(&event(3, 1, 1), 30));
        // A frame sent before the deciding one is the last: still attributable.
        assert!(log.received(&event(0, 2, 1), 30));
        assert_eq!(log.unattributed(), 2);
        assert_eq!(log.event().len(), 1);
        assert_eq!(log.total().len(), 1);
    }

    #[test]
    fn rss_of_this_process_is_positive_and_a_missing_process_is_an_error() {
        assert!(rss_kib(std::process::id()).unwrap() > 0);
        let e = rss_kib(u32::MAX).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot read /proc/4294967295/status"),
            "{e}"
        );
    }
}
