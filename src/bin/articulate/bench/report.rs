//! The report of one `articulate bench` run (its `--json` output) and what it reads of the
//! machine from /proc: load average, CPU model and the daemon's resident set size.

use articulate::latency::Percentiles;
use serde::{Deserialize, Serialize};

/// Reading a process's resident set size from /proc failed.
#[derive(Debug, thiserror::Error)]
pub enum RssError {
    /// Reading /proc failed.
    #[error("cannot read {path}: {source}")]
    Read {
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
    /// `after_all / after_first_minute - 1`, percent (includes the stream's refits: its raw
    /// frames and the batch fits' working set until its last, `window.refit_at_s`).
    pub growth_pct: f64,
    /// RSS a simulated minute after the stream's last refit, KiB (none when the replay is
    /// shorter).
    #[serde(default)]
    pub after_refits_kib: Option<u64>,
    /// `after_all / after_refits - 1`, percent: the growth with the stream's age once it no
    /// longer refits.
    #[serde(default)]
    pub growth_after_refits_pct: Option<f64>,
}

/// The event phase's latencies with a `state_dir` and the journal on or off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuaranteeCost {
    /// `daemon.journal`.
    pub journal: bool,
    /// Frame published -> accepted into its ring, µs.
    pub ingest_us: Percentiles,
    /// The daemon's part of the event latency, ms (as `event_daemon_ms`).
    pub event_daemon_ms: Percentiles,
    /// Events received.
    pub events: u64,
}

/// One replay of the bundled recording through both bridges (the bridge phase).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LosslessRun {
    /// Its stream id.
    pub stream: u32,
    /// Frames in the recording.
    pub frames: u64,
    /// Replay speed, times the recording's 60 Hz.
    pub speed: f64,
    /// Frames the replay sent, had acknowledged by the daemon, re-sent and lost (its own
    /// counts, the exactly-once protocol across both bridges).
    pub sent: u64,
    /// See `sent`.
    pub acknowledged: u64,
    /// See `sent`.
    pub resent: u64,
    /// See `sent`.
    pub lost: u64,
    /// The daemon's counters of the stream: accepted, processed, lost (gaps), dropped (ring
    /// full).
    pub daemon_accepted: u64,
    /// See `daemon_accepted`.
    pub daemon_processed: u64,
    /// See `daemon_accepted`.
    pub daemon_lost: u64,
    /// See `daemon_accepted`.
    pub daemon_dropped: u64,
    /// The two bridges' counters at their exit (on the first run: they cover every run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridges: Option<serde_json::Value>,
}

/// The event phase's daemon with one emission family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmissionCost {
    /// `gaussian` or `ar`.
    pub emission: String,
    /// End to end from the deciding frame, ms (as `event_ms`).
    pub event_ms: Percentiles,
    /// The daemon's own part, ms (as `event_daemon_ms`).
    pub event_daemon_ms: Percentiles,
    /// CPU time of the daemon process over the phase, s (user + system).
    pub daemon_cpu_s: f64,
    /// Seconds of 60 Hz capture it modelled (streams x frames / 60).
    pub stream_s: f64,
    /// `daemon_cpu_s / stream_s`: the share of one core a 60 Hz stream takes.
    pub cores_per_stream: f64,
}

/// One throughput pass of the bridge phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThroughputPass {
    /// Through the daemon bridge over zenoh (else straight into the daemon's frames service).
    pub bridged: bool,
    /// Its stream id.
    pub stream: u32,
    /// Frames sent.
    pub frames: u64,
    /// First send to the last frame's acknowledgement, s.
    pub seconds: f64,
    /// `frames / seconds`.
    pub frames_per_s: f64,
}

/// The bridge phase (`articulate bridge` on loopback; built with the feature `bridge`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeReport {
    /// Frame one-way latency straight over iceoryx2, the helper and receiver of
    /// `ipc_one_way_us` on one service, µs (the reference of the next).
    pub frame_straight_us: Percentiles,
    /// The same helper and receiver with a rig bridge and a daemon bridge in between (helper ->
    /// iceoryx2 -> rig bridge -> zenoh over loopback TCP -> daemon bridge -> iceoryx2 ->
    /// receiver), µs.
    pub frame_bridged_us: Percentiles,
    /// Per event: received over zenoh from the daemon bridge minus received straight from the
    /// daemon's events service, same event, same process, µs: what the events hop adds.
    pub event_hop_us: Percentiles,
    /// Events received straight, over zenoh, and on both (the hop's sample).
    pub events_iceoryx2: u64,
    /// See `events_iceoryx2`.
    pub events_zenoh: u64,
    /// See `events_iceoryx2`.
    pub events_matched: u64,
    /// The bundled recording at 10x through both bridges, one run per stream.
    pub lossless: Vec<LosslessRun>,
    /// Frames a throughput pass keeps unacknowledged at most.
    pub throughput_in_flight: u64,
    /// Throughput passes, straight and through one bridge, interleaved.
    pub throughput: Vec<ThroughputPass>,
    /// Median frames/s through the bridge / median straight.
    pub throughput_ratio: f64,
    /// Frames the daemon bridge held back during the passes (the daemon took none of them for
    /// over a second) and sent again when the daemon asked; a pass with any ran slower.
    #[serde(default)]
    pub throughput_undelivered: u64,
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
    /// The same, measured while the event phase's daemon models its streams (on this
    /// process's other thread, from the end of their fit): the raw reference for `ingest_us`
    /// under the same load.
    #[serde(default)]
    pub ipc_one_way_under_load_us: Option<Percentiles>,
    /// Frame published -> accepted into the daemon's stream ring, µs.
    pub ingest_us: Percentiles,
    /// End to end, ms: the frame whose processing decided a unit motion's event sent -> the
    /// event received by a subscriber (the daemon's own cost, settle delay excluded; see
    /// [`SendLog`](super::send_log::SendLog)).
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
    /// The cost of the exactly-once guarantees: the event phase again (at `durability_speed`)
    /// with a `state_dir`, checkpoints every second, and the journal on, then off.
    #[serde(default)]
    pub guarantees: Vec<GuaranteeCost>,
    /// The event phase with each emission family: Gaussian states (the default config, the run
    /// above) and autoregressive states (`emission = "ar"`, the same streams).
    #[serde(default)]
    pub emissions: Vec<EmissionCost>,
    /// Concurrent 60 Hz streams carried with the default model config.
    pub streams_sustained: usize,
    /// The step-up's probes.
    pub streams_probes: Vec<(usize, bool)>,
    /// Sweep time over the grid of window length, L and D.
    pub sweep_ms: Vec<SweepCell>,
    /// Daemon RSS, long replay against its first minute.
    pub rss: RssReport,
    /// The bridge phase (none in a build without the feature `bridge`).
    #[serde(default)]
    pub bridge: Option<BridgeReport>,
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

/// CPU time process `pid` has used, user and system, s (/proc/PID/stat; None when unreadable).
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of stat(5), 12 and 13 after the name and state.
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks / hz as f64)
}

/// The resident set size of process `pid`, KiB (VmRSS of /proc/PID/status).
pub fn rss_kib(pid: u32) -> Result<u64, RssError> {
    let path = format!("/proc/{pid}/status");
    let text = std::fs::read_to_string(&path).map_err(|source| RssError::Read {
        path: path.clone(),
        source,
    })?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .ok_or(RssError::NoRss { path })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_of_this_process_grows_and_a_missing_process_has_none() {
        let before = cpu_seconds(std::process::id()).unwrap();
        let mut x = 0u64;
        let until = std::time::Instant::now() + std::time::Duration::from_millis(300);
        while std::time::Instant::now() < until {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let after = cpu_seconds(std::process::id()).unwrap();
        assert!(after > before, "{before} -> {after} ({x})");
        assert_eq!(cpu_seconds(u32::MAX), None);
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
