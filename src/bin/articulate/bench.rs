//! `articulate bench [--json] [--quick]`: latency and throughput over real iceoryx2 processes.
//!
//! Phases (each with its own service names, `articulate-bench-<pid>-<phase>/...`):
//! 1. `ipc_one_way_us`: a child process (this binary, hidden `--helper-publish`) publishes frames
//!    stamped with CLOCK_MONOTONIC at send; this process sleeps in a WaitSet and records
//!    receive - stamp. The reference for 2.
//! 2. `ingest_us` and `event_ms`: a daemon child with `daemon.latency_stats`; this process
//!    publishes several concurrent streams (synthetic recordings with planted unit motions, one
//!    seed each, at 60 Hz; stamps = send time), remembers the send time of every frame
//!    ([`articulate::bench::SendLog`]) and subscribes to events in a WaitSet. The daemon records
//!    accept - stamp (ingest); this process records, per event received before the daemon is
//!    stopped, receive time - send time of the event's `decided_frame` (`event_ms`, the daemon's
//!    own cost) and of its last frame (`event_total_ms`, with the settle delay). The daemon's
//!    own event hook (deciding frame's stamp -> hand-over to its publisher) is the breakdown.
//! 3. `streams_sustained`: one daemon with the default model config; streams are added (each
//!    pre-filled to a full window at high rate), then all active streams run at 60 Hz while the
//!    backlog (accepted - processed - dropped) is sampled from the stats file; the count steps up
//!    while the backlog does not grow and nothing is dropped ([`articulate::bench::step_up`]).
//! 4. `sweep_ms`: blocked Gibbs sweeps in this process over a grid of T, L, D.
//! 5. RSS: a daemon fed one stream as fast as it processes, for a simulated hour (quick: 3
//!    minutes); VmRSS after the first simulated minute and at the end.

use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::bench::{self, Report, RssReport, SendLog, StepPlan, SweepCell};
use articulate::config::Config;
use articulate::daemon::Stats;
use articulate::frame::Recording;
use articulate::ipc::ports::{self, EventSubscriber, FramePublisher, Svc};
use articulate::ipc::{Frame, monotonic_ns};
use articulate::latency::{Latency, Percentiles};
use articulate::model::{Priors, StickyHdpHmm};
use articulate::synth::{SynthSpec, Synthetic};
use iceoryx2::prelude::*;

/// Measures latency and throughput of the daemon over real iceoryx2 processes.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print the report as JSON (instead of the table).
    #[arg(long)]
    pub json: bool,
    /// A short run (under a minute) for CI smoke use; figures are indicative only.
    #[arg(long)]
    pub quick: bool,
    /// Internal: publish `--helper-count` stamped frames at `--helper-rate` Hz on this service.
    #[arg(long, hide = true)]
    pub helper_publish: Option<String>,
    /// Internal: frames the helper publishes.
    #[arg(long, hide = true, default_value_t = 0)]
    pub helper_count: u64,
    /// Internal: the helper's rate, Hz.
    #[arg(long, hide = true, default_value_t = 60.0)]
    pub helper_rate: f64,
    /// Experiments: run only the latency phases (ipc_one_way, ingest and events) and print
    /// their figures as JSON.
    #[arg(long, hide = true)]
    pub latency_only: bool,
    /// Experiments: concurrent streams of the event phase.
    #[arg(long, hide = true)]
    pub event_streams: Option<usize>,
    /// Experiments: length of each event-phase stream, s, published at real time.
    #[arg(long, hide = true)]
    pub event_seconds: Option<f64>,
    /// Experiments: `daemon.workers` of the event phase's daemon (default: the config's).
    #[arg(long, hide = true)]
    pub daemon_workers: Option<usize>,
}

/// Durations and sizes of one run.
struct Plan {
    ipc_frames: u64,
    ipc_rate_hz: f64,
    /// Concurrent streams of the event phase, frames each, and their speed (1 = real time).
    event_streams: usize,
    event_frames: usize,
    event_speed: f64,
    step: StepPlan,
    measure_s: f64,
    grid_frames: &'static [usize],
    grid_truncation: &'static [usize],
    grid_dims: &'static [usize],
    rss_simulated_s: f64,
    /// `daemon.workers` for the event phase (None: the default config's).
    event_workers: Option<usize>,
}

const RATE_HZ: f64 = 60.0;

impl Plan {
    fn new(quick: bool) -> Self {
        if quick {
            Self {
                ipc_frames: 300,
                ipc_rate_hz: RATE_HZ,
                event_streams: 2,
                event_frames: 4800,
                event_speed: 4.0,
                step: StepPlan {
                    start: 1,
                    factor: 2.0,
                    max: 4,
                    resolution: 1,
                },
                measure_s: 2.0,
                grid_frames: &[300, 1200],
                grid_truncation: &[30],
                grid_dims: &[4],
                rss_simulated_s: 180.0,
                event_workers: None,
            }
        } else {
            Self {
                ipc_frames: 1800,
                ipc_rate_hz: RATE_HZ,
                // 4 x 120 s at real time: ~60 events per stream after the 20 s model fit.
                event_streams: 4,
                event_frames: 7200,
                event_speed: 1.0,
                // +25 % per step: an overshoot leaves a backlog the next probe must drain first.
                step: StepPlan {
                    start: 8,
                    factor: 1.25,
                    max: 400,
                    resolution: 4,
                },
                measure_s: 6.0,
                grid_frames: &[300, 1200, 2400],
                grid_truncation: &[10, 30, 60],
                grid_dims: &[3, 8],
                rss_simulated_s: 3600.0,
                event_workers: None,
            }
        }
    }

    /// The plan with the experiment overrides of `args`.
    fn from_args(args: &Args) -> anyhow::Result<Self> {
        let mut plan = Self::new(args.quick);
        if let Some(n) = args.event_streams {
            if n == 0 {
                bail!("--event-streams must be at least 1");
            }
            plan.event_streams = n;
        }
        if let Some(s) = args.event_seconds {
            if !(s.is_finite() && s >= 1.0) {
                bail!("--event-seconds must be at least 1, got {s}");
            }
            plan.event_frames = (s * RATE_HZ) as usize;
            plan.event_speed = 1.0;
        }
        plan.event_workers = args.daemon_workers;
        Ok(plan)
    }
}

fn sigterm(pid: u32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

/// A daemon child process with its own services, config and stats file.
struct Daemon {
    child: Child,
    dir: PathBuf,
    stats: PathBuf,
    events: String,
}

impl Daemon {
    /// Starts `articulate daemon` with `config` (services, stats file set here); returns once
    /// its frames subscriber and listener exist.
    fn start(
        node: &Node<Svc>,
        phase: &str,
        mut config: Config,
    ) -> anyhow::Result<(Self, FramePublisher)> {
        let pid = std::process::id();
        let base = format!("articulate-bench-{pid}-{phase}");
        let dir = std::env::temp_dir().join(&base);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let stats = dir.join("stats.json");
        config.ipc.frames_service = format!("{base}/frames");
        config.ipc.events_service = format!("{base}/events");
        config.daemon.stats_file = stats.display().to_string();
        let path = dir.join("config.toml");
        std::fs::write(&path, toml::to_string(&config)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let publisher = FramePublisher::new(node, &config.ipc.frames_service)?;
        let child = Command::new(std::env::current_exe()?)
            .arg("daemon")
            .arg("--config")
            .arg(&path)
            .env(
                "ARTICULATE_LOG",
                std::env::var("ARTICULATE_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .context("cannot start the daemon")?;
        let mut d = Self {
            child,
            dir,
            stats,
            events: config.ipc.events_service,
        };
        let waited = Instant::now();
        while publisher.n_subscribers() == 0 {
            if d.child.try_wait()?.is_some() || waited.elapsed() > Duration::from_secs(30) {
                bail!("the {phase} daemon did not come up");
            }
            if node.wait(Duration::from_millis(2)).is_err() {
                bail!("interrupted");
            }
        }
        Ok((d, publisher))
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The latest counters (None before the first stats interval).
    fn stats(&self) -> Option<Stats> {
        let text = std::fs::read_to_string(&self.stats).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// SIGTERM, wait, and the final counters.
    fn stop(mut self) -> anyhow::Result<Stats> {
        sigterm(self.child.id());
        let status = self.child.wait()?;
        if !status.success() {
            bail!("the daemon exited with {status}");
        }
        let stats = self.stats().context("the daemon wrote no final stats")?;
        if !stats.final_record {
            bail!("the daemon's stats file is not its final record");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        Ok(stats)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            sigterm(self.child.id());
            let _ = self.child.wait();
        }
    }
}

/// The hidden helper: publishes stamped frames at a rate (the `ipc_one_way_us` sender).
fn helper_publish(service: &str, count: u64, rate_hz: f64) -> anyhow::Result<ExitCode> {
    let node = ports::node(&format!("articulate-bench-helper-{}", std::process::id()))?;
    let publisher = FramePublisher::new(&node, service)?;
    let waited = Instant::now();
    while publisher.n_subscribers() == 0 {
        if waited.elapsed() > Duration::from_secs(30)
            || node.wait(Duration::from_millis(2)).is_err()
        {
            bail!("no subscriber on {service}");
        }
    }
    let values = [0.5f32; 16];
    let start = Instant::now();
    for seq in 0..count {
        let due = Duration::from_secs_f64(seq as f64 / rate_hz);
        let now = start.elapsed();
        if due > now && node.wait(due - now).is_err() {
            break;
        }
        let frame = Frame::new(0, seq, monotonic_ns(), &values)?;
        if !publisher.send_delivered(&node, &frame, Duration::from_secs(10))? {
            break;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Phase 1: a helper publishes, this process receives in a WaitSet.
fn ipc_one_way(node: &Node<Svc>, plan: &Plan) -> anyhow::Result<Percentiles> {
    let service = format!("articulate-bench-{}-ipc/frames", std::process::id());
    let subscriber = ports::frames_service(node, &service)?
        .subscriber_builder()
        .buffer_size(ports::FRAMES_BUFFER)
        .create()
        .map_err(|e| anyhow::anyhow!("create subscriber: {e:?}"))?;
    let listener = ports::wake_service(node, &service)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("create listener: {e:?}"))?;
    let waitset = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("create waitset: {e:?}"))?;
    let on_frames = waitset
        .attach_notification(&listener)
        .map_err(|e| anyhow::anyhow!("attach listener: {e:?}"))?;
    let _guard = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| anyhow::anyhow!("attach interval: {e:?}"))?;
    let mut child = Command::new(std::env::current_exe()?)
        .args(["bench", "--helper-publish", &service])
        .arg("--helper-count")
        .arg(plan.ipc_frames.to_string())
        .arg("--helper-rate")
        .arg(plan.ipc_rate_hz.to_string())
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start the publisher helper")?;
    let mut lat = Latency::new();
    let mut failure: Option<anyhow::Error> = None;
    let (mut done, mut exited) = (false, false);
    while !done {
        let r = waitset.wait_and_process_once(|id| {
            if id.has_event_from(&on_frames)
                && let Err(e) = listener.try_wait(|_| {})
            {
                failure = Some(anyhow::anyhow!("consume notifications: {e:?}"));
                return CallbackProgression::Stop;
            }
            loop {
                match subscriber.receive() {
                    Ok(Some(s)) => {
                        lat.record_ns(monotonic_ns().saturating_sub(s.payload().capture_ns()))
                    }
                    Ok(None) => break,
                    Err(e) => {
                        failure = Some(anyhow::anyhow!("receive: {e:?}"));
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        });
        if let Some(e) = failure.take() {
            return Err(e);
        }
        if matches!(
            r,
            Ok(iceoryx2::waitset::WaitSetRunResult::TerminationRequest) | Err(_)
        ) {
            bail!("interrupted");
        }
        // After the helper exits, one more wake-up (at most the interval) drains what it sent.
        done = lat.len() >= plan.ipc_frames || exited;
        exited = child.try_wait()?.is_some();
    }
    let _ = child.wait();
    lat.percentiles(1e3).context("no frame received")
}

/// Frame `t` of stream `stream` from the shared recording (each stream starts elsewhere).
fn fill_frame(rec: &Recording, stream: u32, t: u64, values: &mut [f32]) {
    let row = (t as usize + stream as usize * 397) % rec.n_frames();
    for (v, x) in values.iter_mut().zip(rec.frame(row)) {
        *v = *x as f32;
    }
}

/// Sends one frame stamped with the send time; returns the stamp.
fn send_values(
    node: &Node<Svc>,
    publisher: &FramePublisher,
    stream: u32,
    seq: u64,
    values: &[f32],
) -> anyhow::Result<u64> {
    let stamp = monotonic_ns();
    let frame = Frame::new(stream, seq, stamp, values)?;
    if !publisher.send_delivered(node, &frame, Duration::from_secs(30))? {
        bail!("interrupted");
    }
    Ok(stamp)
}

fn send(
    node: &Node<Svc>,
    publisher: &FramePublisher,
    rec: &Recording,
    stream: u32,
    seq: u64,
    values: &mut [f32],
) -> anyhow::Result<()> {
    fill_frame(rec, stream, seq, values);
    send_values(node, publisher, stream, seq, values).map(|_| ())
}

/// What phase 2 measured.
struct EventPhase {
    ingest: Percentiles,
    log: SendLog,
    daemon_event: Percentiles,
}

/// Phase 2: ingest and end-to-end event latency through a daemon with `daemon.latency_stats`,
/// `plan.event_streams` concurrent streams (one synthetic recording each).
fn ingest_and_events(node: &Node<Svc>, plan: &Plan) -> anyhow::Result<EventPhase> {
    let recs: Vec<Recording> = (0..plan.event_streams)
        .map(|s| {
            Synthetic::generate(&SynthSpec {
                seed: 7 + s as u64,
                n_frames: plan.event_frames,
                ..SynthSpec::default()
            })
            .recording
        })
        .collect();
    let mut config = Config::default();
    config.daemon.latency_stats = true;
    config.daemon.stats_interval_s = 0.1;
    if let Some(w) = plan.event_workers {
        config.daemon.workers = w;
    }
    let (daemon, publisher) = Daemon::start(node, "ingest", config)?;
    let events = EventSubscriber::new(node, &daemon.events)?;
    let waitset = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("create waitset: {e:?}"))?;
    let on_events = waitset
        .attach_notification(events.listener())
        .map_err(|e| anyhow::anyhow!("attach events listener: {e:?}"))?;
    let mut log = SendLog::new(plan.event_streams, plan.event_frames);
    // Sleeps in the WaitSet until `deadline` (or an event), recording every event received.
    let wait_until = |log: &mut SendLog, deadline: Instant| -> anyhow::Result<()> {
        let mut failure = None;
        let mut record = |e: &articulate::ipc::UnitMotionEvent| {
            log.received(e, monotonic_ns());
        };
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            // Below the 1 us resolution a timeout may read as "forever" (see ports.rs).
            if left < Duration::from_micros(1) {
                events.drain(&mut record)?;
                return Ok(());
            }
            let r = waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&on_events)
                            && let Err(e) = events.drain(&mut record)
                        {
                            failure = Some(e);
                            return CallbackProgression::Stop;
                        }
                        CallbackProgression::Continue
                    },
                    left,
                )
                .map_err(|e| anyhow::anyhow!("wait for events: {e:?}"))?;
            if let Some(e) = failure.take() {
                return Err(e.into());
            }
            if r == iceoryx2::waitset::WaitSetRunResult::TerminationRequest {
                bail!("interrupted");
            }
        }
    };
    let mut values = vec![0f32; recs[0].n_dims];
    let rate = RATE_HZ * plan.event_speed;
    let start = Instant::now();
    for t in 0..plan.event_frames {
        wait_until(&mut log, start + Duration::from_secs_f64(t as f64 / rate))?;
        for (s, rec) in recs.iter().enumerate() {
            for (v, x) in values.iter_mut().zip(rec.frame(t)) {
                *v = *x as f32;
            }
            let seq = log.n_sent(s);
            let stamp = send_values(node, &publisher, s as u32, seq, &values)?;
            log.sent(s, stamp);
        }
    }
    // Let the daemon process every frame, then stop. Only events received before the stop
    // count: the ones flushed at shutdown are triggered by the shutdown, not by a frame.
    let n_frames = plan.event_frames as u64;
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until {
        wait_until(&mut log, Instant::now() + Duration::from_millis(50))?;
        let done = daemon.stats().is_some_and(|st| {
            st.streams.len() == plan.event_streams
                && st
                    .streams
                    .iter()
                    .all(|s| s.processed + s.dropped >= n_frames)
        });
        if done {
            break;
        }
    }
    // Events decided by the last frames are in flight for a moment longer.
    wait_until(&mut log, Instant::now() + Duration::from_millis(200))?;
    let stats = daemon.stop()?;
    let ingest = stats
        .ingest_latency_us
        .context("the daemon recorded no ingest latency")?;
    let daemon_event = stats
        .event_latency_us
        .context("the daemon emitted no event (no unit motion found in the recordings)")?;
    let us_to_ms = |p: Percentiles| Percentiles {
        p50: p.p50 / 1e3,
        p99: p.p99 / 1e3,
        p999: p.p999 / 1e3,
        max: p.max / 1e3,
        ..p
    };
    Ok(EventPhase {
        ingest,
        log,
        daemon_event: us_to_ms(daemon_event),
    })
}

/// Frames waiting in the rings of streams `0..n` and dropped in all, from a stats record.
fn backlog(stats: &Stats) -> (u64, u64) {
    let mut waiting = 0;
    let mut dropped = 0;
    for s in &stats.streams {
        waiting += s.accepted.saturating_sub(s.processed + s.dropped);
        dropped += s.dropped;
    }
    (waiting, dropped)
}

/// Phase 3 state: one daemon; streams `0..warmed` have full windows.
struct Streams<'a> {
    node: &'a Node<Svc>,
    rec: &'a Recording,
    daemon: Daemon,
    publisher: FramePublisher,
    next_seq: Vec<u64>,
    values: Vec<f32>,
    window: u64,
    tick: usize,
}

impl Streams<'_> {
    /// The next `k` frames of stream `s`.
    fn send_next(&mut self, s: usize, k: usize) -> anyhow::Result<()> {
        for _ in 0..k {
            let seq = self.next_seq[s];
            send(
                self.node,
                &self.publisher,
                self.rec,
                s as u32,
                seq,
                &mut self.values,
            )?;
            self.next_seq[s] += 1;
        }
        Ok(())
    }

    /// One 60 Hz period: a frame of each of streams `0..n`.
    fn send_round(&mut self, n: usize) -> anyhow::Result<()> {
        (0..n).try_for_each(|s| self.send_next(s, 1))
    }

    /// Runs streams `0..n` at 60 Hz for `seconds`, calling `sample` after each stats write;
    /// returns the fraction of the nominal rate actually published (this process shares the
    /// cores with the daemon and falls behind when they are saturated).
    fn run_for(
        &mut self,
        n: usize,
        seconds: f64,
        mut sample: impl FnMut(f64, &Stats),
    ) -> anyhow::Result<f64> {
        let start = Instant::now();
        let mut round = 0u64;
        let mut last_uptime = -1.0;
        while start.elapsed().as_secs_f64() < seconds {
            let due = Duration::from_secs_f64(round as f64 / RATE_HZ);
            let now = start.elapsed();
            if due > now && self.node.wait(due - now).is_err() {
                bail!("interrupted");
            }
            self.send_round(n)?;
            round += 1;
            if let Some(st) = self.daemon.stats()
                && st.uptime_s != last_uptime
            {
                last_uptime = st.uptime_s;
                sample(start.elapsed().as_secs_f64(), &st);
            }
        }
        Ok(round as f64 / (start.elapsed().as_secs_f64() * RATE_HZ))
    }

    /// Pre-fills streams up to `n` to a full window (streams already active keep their 60 Hz),
    /// then waits for the backlog to clear; false if it does not within `limit`.
    fn warm(&mut self, n: usize, limit: Duration) -> anyhow::Result<bool> {
        let start = Instant::now();
        let mut round = 0u64;
        loop {
            let cold: Vec<usize> = (0..n).filter(|&s| self.next_seq[s] < self.window).collect();
            if cold.is_empty() {
                break;
            }
            if start.elapsed() > limit {
                return Ok(false); // the daemon cannot even take the pre-fill
            }
            // The active streams at 60 Hz, the cold ones 20 frames per period.
            let due = Duration::from_secs_f64(round as f64 / RATE_HZ);
            let now = start.elapsed();
            if due > now && self.node.wait(due - now).is_err() {
                bail!("interrupted");
            }
            round += 1;
            for s in 0..n {
                self.send_next(s, if cold.contains(&s) { 20 } else { 1 })?;
            }
        }
        let margin = (n * self.tick) as u64 * 2;
        let mut clear = false;
        while !clear && start.elapsed() < limit {
            self.run_for(n, 0.5, |_, st| clear = backlog(st).0 <= margin)?;
        }
        Ok(clear)
    }

    /// The step-up probe: do `n` streams hold for `seconds`?
    fn probe(&mut self, n: usize, seconds: f64) -> anyhow::Result<bool> {
        if self.next_seq.len() < n {
            self.next_seq.resize(n, 0);
        }
        if !self.warm(n, Duration::from_secs_f64(20.0 + seconds * 2.0))? {
            return Ok(false);
        }
        let mut samples = Vec::new();
        let mut dropped = (None, 0);
        let offered = self.run_for(n, seconds, |t, st| {
            let (waiting, d) = backlog(st);
            samples.push((t, waiting as f64));
            dropped.0.get_or_insert(d);
            dropped.1 = d;
        })?;
        let dropped = dropped.1 - dropped.0.unwrap_or(dropped.1);
        let margin = (n * self.tick) as f64 * 2.0;
        let ok = bench::sustained(&samples, dropped, margin, offered);
        tracing::info!(
            streams = n,
            offered,
            growth_frames = bench::slope(&samples) * seconds,
            margin,
            dropped,
            ok,
            "streams probe"
        );
        Ok(ok)
    }
}

/// Phase 3: the largest number of 60 Hz streams the default model config carries.
fn streams_sustained(
    node: &Node<Svc>,
    plan: &Plan,
    rec: &Recording,
) -> anyhow::Result<bench::StepOutcome> {
    let mut config = Config::default();
    config.daemon.stats_interval_s = 0.25;
    config.daemon.max_streams = plan.step.max + 1;
    let frames = config.window_frames();
    let (window, tick) = (frames.frames as u64, frames.tick);
    let (daemon, publisher) = Daemon::start(node, "streams", config)?;
    let mut st = Streams {
        node,
        rec,
        daemon,
        publisher,
        next_seq: Vec::new(),
        values: vec![0f32; rec.n_dims],
        window,
        tick,
    };
    let seconds = plan.measure_s;
    let out = bench::step_up(plan.step, |n| st.probe(n, seconds))??;
    st.daemon.stop()?;
    Ok(out)
}

/// Phase 4: mean sweep time over the grid.
fn sweep_grid(plan: &Plan) -> anyhow::Result<Vec<SweepCell>> {
    let mut cells = Vec::new();
    for &dims in plan.grid_dims {
        let rec = Synthetic::generate(&SynthSpec {
            n_channels: dims,
            n_latent: dims.min(3),
            n_frames: *plan.grid_frames.iter().max().unwrap_or(&1200),
            ..SynthSpec::default()
        })
        .recording;
        for &frames in plan.grid_frames {
            let data = &rec.values[..frames * dims];
            let var = articulate::reduce::column_variance(data, dims);
            for &truncation in plan.grid_truncation {
                let mut config = Config::default().model;
                config.truncation = truncation;
                let priors = Priors::from_config(&config, &var)?;
                let mut model = StickyHdpHmm::new(&config, priors)?;
                let mut rng = articulate::rng::seeded(0);
                model.init_from_data(&[data], &mut rng)?;
                let mut labels = vec![Vec::new()];
                for _ in 0..3 {
                    model.sweep(&[data], &mut labels, &mut rng)?;
                }
                let n = 5;
                let start = Instant::now();
                for _ in 0..n {
                    model.sweep(&[data], &mut labels, &mut rng)?;
                }
                cells.push(SweepCell {
                    frames,
                    truncation,
                    dims,
                    ms: start.elapsed().as_secs_f64() * 1e3 / n as f64,
                });
            }
        }
    }
    Ok(cells)
}

/// Phase 5: RSS after the first simulated minute against after the whole replay.
fn rss(node: &Node<Svc>, plan: &Plan, rec: &Recording) -> anyhow::Result<RssReport> {
    let mut config = Config::default();
    config.daemon.stats_interval_s = 0.1;
    let (daemon, publisher) = Daemon::start(node, "rss", config)?;
    let total = (plan.rss_simulated_s * RATE_HZ) as u64;
    let minute = (60.0 * RATE_HZ) as u64;
    let mut values = vec![0f32; rec.n_dims];
    let mut first_minute = None;
    let processed = |d: &Daemon| {
        d.stats()
            .and_then(|s| s.streams.first().map(|s| (s.processed, s.dropped)))
            .unwrap_or((0, 0))
    };
    let chunk = 1000u64;
    let mut sent = 0u64;
    while sent < total {
        let upto = (sent + chunk).min(total);
        while sent < upto {
            send(node, &publisher, rec, 0, sent, &mut values)?;
            sent += 1;
        }
        // Keep at most two chunks in flight so the ring never overflows.
        loop {
            let (p, dropped) = processed(&daemon);
            if dropped > 0 {
                bail!("the RSS replay overran the daemon's ring ({dropped} frames dropped)");
            }
            if first_minute.is_none() && p >= minute {
                first_minute = Some(bench::rss_kib(daemon.pid())?);
            }
            if p + 2 * chunk >= sent || node.wait(Duration::from_millis(20)).is_err() {
                break;
            }
        }
    }
    loop {
        let (p, _) = processed(&daemon);
        if first_minute.is_none() && p >= minute {
            first_minute = Some(bench::rss_kib(daemon.pid())?);
        }
        if p >= total || node.wait(Duration::from_millis(20)).is_err() {
            break;
        }
    }
    let after_all = bench::rss_kib(daemon.pid())?;
    daemon.stop()?;
    let first = first_minute.context("the daemon never processed a minute of frames")?;
    Ok(RssReport {
        simulated_s: plan.rss_simulated_s,
        after_first_minute_kib: first,
        after_all_kib: after_all,
        growth_pct: (after_all as f64 / first as f64 - 1.0) * 100.0,
    })
}

fn row(name: &str, p: &Percentiles) -> String {
    format!(
        "{name:<16} {:>8} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
        p.n, p.p50, p.p99, p.p999, p.max
    )
}

fn print_table(r: &Report) {
    println!(
        "articulate bench{} on {} cores ({}), load {:.2} at start, {:.0} s",
        if r.quick { " --quick" } else { "" },
        r.nproc,
        r.cpu,
        r.load_avg_start,
        r.wall_s
    );
    println!(
        "{:<16} {:>8} {:>10} {:>10} {:>10} {:>10}",
        "metric", "n", "p50", "p99", "p99.9", "max"
    );
    println!("{}", row("ipc_one_way_us", &r.ipc_one_way_us));
    println!("{}", row("ingest_us", &r.ingest_us));
    println!("{}", row("event_ms", &r.event_ms));
    println!("{}", row("event_total_ms", &r.event_total_ms));
    println!("{}", row(" daemon part", &r.event_daemon_ms));
    println!(
        "events: {} streams x {:.0} s at {:.0} Hz, {} unattributed",
        r.event_streams, r.event_stream_s, r.event_rate_hz, r.event_unattributed
    );
    let probes: Vec<String> = r
        .streams_probes
        .iter()
        .map(|(n, ok)| format!("{n}{}", if *ok { "+" } else { "-" }))
        .collect();
    println!(
        "streams_sustained {} (probes: {})",
        r.streams_sustained,
        probes.join(" ")
    );
    println!("sweep_ms   T      L   D      ms");
    for c in &r.sweep_ms {
        println!(
            "         {:>5} {:>4} {:>3} {:>7.3}",
            c.frames, c.truncation, c.dims, c.ms
        );
    }
    println!(
        "rss_kib after 60 s {} / after {:.0} s {} ({:+.1} %)",
        r.rss.after_first_minute_kib, r.rss.simulated_s, r.rss.after_all_kib, r.rss.growth_pct
    );
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(service) = &args.helper_publish {
        return helper_publish(service, args.helper_count, args.helper_rate);
    }
    let started = Instant::now();
    let plan = Plan::from_args(args)?;
    let load = bench::load_avg();
    let node = ports::node(&format!("articulate-bench-{}", std::process::id()))?;
    let rec = Synthetic::generate(&SynthSpec::default()).recording;
    let phase = |name: &str| tracing::info!("bench phase: {name}");
    phase("ipc_one_way");
    let ipc = ipc_one_way(&node, &plan)?;
    phase("ingest and events");
    let events = ingest_and_events(&node, &plan)?;
    let event_ms = events
        .log
        .event()
        .percentiles(1e6)
        .context("no event was received before the daemon was stopped")?;
    let event_total_ms = events
        .log
        .total()
        .percentiles(1e6)
        .context("no event was received before the daemon was stopped")?;
    if args.latency_only {
        let v = serde_json::json!({
            "load_avg_start": load,
            "load_avg_end": bench::load_avg(),
            "event_streams": plan.event_streams,
            "event_frames": plan.event_frames,
            "daemon_workers": plan.event_workers,
            "ipc_one_way_us": ipc,
            "ingest_us": events.ingest,
            "event_ms": event_ms,
            "event_daemon_ms": events.daemon_event,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    phase("streams_sustained");
    let streams = streams_sustained(&node, &plan, &rec)?;
    phase("sweep grid");
    let sweep = sweep_grid(&plan)?;
    phase("rss");
    let rss = rss(&node, &plan, &rec)?;
    let report = Report {
        quick: args.quick,
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu: bench::cpu_model(),
        load_avg_start: load,
        ipc_one_way_us: ipc,
        ingest_us: events.ingest,
        event_ms,
        event_total_ms,
        event_daemon_ms: events.daemon_event,
        event_streams: plan.event_streams,
        event_stream_s: plan.event_frames as f64 / RATE_HZ,
        event_rate_hz: RATE_HZ * plan.event_speed,
        event_unattributed: events.log.unattributed(),
        streams_sustained: streams.sustained,
        streams_probes: streams.probes,
        sweep_ms: sweep,
        rss,
        wall_s: started.elapsed().as_secs_f64(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(ExitCode::SUCCESS)
}
