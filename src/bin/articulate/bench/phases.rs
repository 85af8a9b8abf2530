//! The bench's phases: IPC one-way latency, ingest and event latency over concurrent streams,
//! streams sustained, the sweep grid and RSS over a simulated hour.

use super::process::*;
use super::*;

/// Phase 1: a helper publishes, this process receives in a WaitSet.
pub(super) fn ipc_one_way(node: &Node<Svc>, plan: &Plan) -> anyhow::Result<Percentiles> {
    raw_one_way(node, "ipc", plan.ipc_frames, plan.ipc_rate_hz)
}

/// The raw iceoryx2 one-way latency of `frames` stamped frames a helper process publishes at
/// `rate_hz` on a service of its own (named after `name`), received in a WaitSet here.
pub(super) fn raw_one_way(
    node: &Node<Svc>,
    name: &str,
    frames: u64,
    rate_hz: f64,
) -> anyhow::Result<Percentiles> {
    let service = format!("articulate-bench-{}-{name}/frames", std::process::id());
    one_way(node, &service, &service, frames, rate_hz)
}

/// The one-way latency of `frames` stamped frames a helper process publishes at `rate_hz` on
/// `publish` (once something subscribes there), received in a WaitSet here on `receive`:
/// the same service for the raw reference, or two services something carries frames between
/// (the bridge phase's two bridges).
pub(super) fn one_way(
    node: &Node<Svc>,
    publish: &str,
    receive: &str,
    frames: u64,
    rate_hz: f64,
) -> anyhow::Result<Percentiles> {
    let subscriber = ports::frames_service(node, receive)?
        .subscriber_builder()
        .buffer_size(ports::FRAMES_BUFFER)
        .create()
        .map_err(|e| anyhow::anyhow!("create subscriber: {e:?}"))?;
    let listener = ports::wake_service(node, receive)?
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
        .args(["bench", "--helper-publish", publish])
        .arg("--helper-count")
        .arg(frames.to_string())
        .arg("--helper-rate")
        .arg(rate_hz.to_string())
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
        done = lat.len() >= frames || exited;
        exited = child.try_wait()?.is_some();
    }
    let _ = child.wait();
    lat.percentiles(1e3).context("no frame received")
}

/// Frame `t` of stream `stream` from the shared recording (each stream starts elsewhere).
pub(super) fn fill_frame(rec: &Recording, stream: u32, t: FrameIndex, values: &mut [f32]) {
    let row = (frame::row(t) + stream as usize * 397) % rec.n_frames();
    for (v, x) in values.iter_mut().zip(rec.frame(row)) {
        *v = *x as f32;
    }
}

/// Sends one frame stamped with the send time; returns the stamp.
pub(super) fn send_values(
    node: &Node<Svc>,
    publisher: &FramePublisher,
    stream: u32,
    seq: FrameIndex,
    values: &[f32],
) -> anyhow::Result<u64> {
    let stamp = monotonic_ns();
    let frame = Frame::new(stream, seq, stamp, values)?;
    if !publisher.send_delivered(node, &frame, Duration::from_secs(30))? {
        bail!("interrupted");
    }
    Ok(stamp)
}

pub(super) fn send(
    node: &Node<Svc>,
    publisher: &FramePublisher,
    rec: &Recording,
    stream: u32,
    seq: FrameIndex,
    values: &mut [f32],
) -> anyhow::Result<()> {
    fill_frame(rec, stream, seq, values);
    send_values(node, publisher, stream, seq, values).map(|_| ())
}

/// What phase 2 measured.
pub(super) struct EventPhase {
    pub(super) ingest: Percentiles,
    pub(super) log: SendLog,
    pub(super) daemon_event: Percentiles,
    /// The daemon process's CPU time when it was stopped, s.
    pub(super) daemon_cpu_s: Option<f64>,
}

/// The event phase's daemon with autoregressive states (otherwise as `ingest_and_events`
/// without durability), at `speed` times real time.
pub(super) fn events_with_ar(
    node: &Node<Svc>,
    plan: &Plan,
    speed: f64,
) -> anyhow::Result<EventPhase> {
    let mut config = event_config(plan, Durability::None, None);
    config.model.emission = articulate::config::EmissionKind::Ar;
    events_through(node, plan, config, speed)
}

/// Phase 2's recordings: one synthetic recording of `plan.event_frames` frames per stream
/// (seeds 7, 8, ...).
fn event_recordings(plan: &Plan) -> Vec<Recording> {
    (0..plan.event_streams)
        .map(|s| {
            Synthetic::generate(&SynthSpec {
                seed: 7 + s as u64,
                n_frames: plan.event_frames,
                ..SynthSpec::default()
            })
            .recording
        })
        .collect()
}

/// What of the exactly-once guarantees phase 2's daemon runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Durability {
    /// No `state_dir` (the defaults): nothing durable.
    None,
    /// A `state_dir` with a checkpoint every second, the event journal on or off.
    StateDir {
        /// `daemon.journal`.
        journal: bool,
    },
}

/// Phase 2's daemon configuration: the defaults with latency recording, a stats record every
/// 0.1 s and `plan.event_workers` workers if set; with `state_dir`, checkpoints there every
/// second and the journal as `durability` says.
fn event_config(
    plan: &Plan,
    durability: Durability,
    state_dir: Option<&std::path::Path>,
) -> Config {
    let mut config = Config::default();
    if let (Durability::StateDir { journal }, Some(dir)) = (durability, state_dir) {
        config.daemon.state_dir = Some(dir.to_path_buf());
        config.daemon.checkpoint_interval = Duration::from_secs(1);
        config.daemon.journal = journal;
    }
    config.daemon.latency_stats = true;
    config.daemon.stats_interval = Duration::from_millis(100);
    if let Some(w) = plan.event_workers {
        config.daemon.workers = std::num::NonZeroUsize::new(w);
    }
    config
}

/// Percentiles in microseconds as milliseconds (the count unchanged).
fn us_to_ms(p: Percentiles) -> Percentiles {
    Percentiles {
        p50: p.p50 / 1e3,
        p99: p.p99 / 1e3,
        p999: p.p999 / 1e3,
        max: p.max / 1e3,
        ..p
    }
}

/// Phase 2: ingest and end-to-end event latency through a daemon with `daemon.latency_stats`,
/// `plan.event_streams` concurrent streams (one synthetic recording each), at `speed` times
/// real time, with the guarantees of `durability` (a fresh `state_dir` under the system's
/// temporary directory, removed afterwards).
pub(super) fn ingest_and_events(
    node: &Node<Svc>,
    plan: &Plan,
    durability: Durability,
    speed: f64,
) -> anyhow::Result<EventPhase> {
    let state_dir = match durability {
        Durability::None => None,
        Durability::StateDir { journal } => {
            let dir = std::env::temp_dir().join(format!(
                "articulate-bench-{}-journal-{journal}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
            Some(dir)
        }
    };
    let phase = events_through(
        node,
        plan,
        event_config(plan, durability, state_dir.as_deref()),
        speed,
    );
    if let Some(dir) = &state_dir {
        let _ = std::fs::remove_dir_all(dir);
    }
    phase
}

fn events_through(
    node: &Node<Svc>,
    plan: &Plan,
    config: Config,
    speed: f64,
) -> anyhow::Result<EventPhase> {
    let recs = event_recordings(plan);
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
    let rate = RATE_HZ * speed;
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
    let daemon_cpu_s = super::report::cpu_seconds(daemon.pid());
    let stats = daemon.stop()?;
    let ingest = stats
        .ingest_latency_us
        .context("the daemon recorded no ingest latency")?;
    let daemon_event = stats
        .event_latency_us
        .context("the daemon emitted no event (no unit motion found in the recordings)")?;
    Ok(EventPhase {
        ingest,
        log,
        daemon_event: us_to_ms(daemon_event),
        daemon_cpu_s,
    })
}

/// Frames waiting in the rings of streams `0..n` and dropped in all, from a stats record.
pub(super) fn backlog(stats: &Stats) -> (u64, u64) {
    let mut waiting = 0;
    let mut dropped = 0;
    for s in &stats.streams {
        waiting += s.accepted.saturating_sub(s.processed + s.dropped);
        dropped += s.dropped;
    }
    (waiting, dropped)
}

/// Phase 3 state: one daemon; streams `0..warmed` have full windows.
pub(super) struct Streams<'a> {
    pub(super) node: &'a Node<Svc>,
    pub(super) rec: &'a Recording,
    pub(super) daemon: Daemon,
    pub(super) publisher: FramePublisher,
    pub(super) next_seq: Vec<FrameIndex>,
    pub(super) values: Vec<f32>,
    pub(super) window: u64,
    pub(super) tick: usize,
}

impl Streams<'_> {
    /// The next `k` frames of stream `s`.
    pub(super) fn send_next(&mut self, s: usize, k: usize) -> anyhow::Result<()> {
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
    pub(super) fn send_round(&mut self, n: usize) -> anyhow::Result<()> {
        (0..n).try_for_each(|s| self.send_next(s, 1))
    }

    /// Runs streams `0..n` at 60 Hz for `seconds`, calling `sample` after each stats write;
    /// returns the fraction of the nominal rate actually published (this process shares the
    /// cores with the daemon and falls behind when they are saturated).
    pub(super) fn run_for(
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
    pub(super) fn warm(&mut self, n: usize, limit: Duration) -> anyhow::Result<bool> {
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
    pub(super) fn probe(&mut self, n: usize, seconds: f64) -> anyhow::Result<bool> {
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
        let ok = search::sustained(&samples, dropped, margin, offered);
        tracing::info!(
            streams = n,
            offered,
            growth_frames = search::slope(&samples) * seconds,
            margin,
            dropped,
            ok,
            "streams probe"
        );
        Ok(ok)
    }
}

/// Phase 3: the largest number of 60 Hz streams the default model config carries.
pub(super) fn streams_sustained(
    node: &Node<Svc>,
    plan: &Plan,
    rec: &Recording,
) -> anyhow::Result<search::StepOutcome> {
    let mut config = plan.streams_config.clone();
    config.daemon.stats_interval = Duration::from_millis(250);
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
    let out = search::step_up(plan.step, |n| st.probe(n, seconds))??;
    st.daemon.stop()?;
    Ok(out)
}

/// Phase 4: mean sweep time over the grid.
pub(super) fn sweep_grid(plan: &Plan) -> anyhow::Result<Vec<SweepCell>> {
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
pub(super) fn rss(node: &Node<Svc>, plan: &Plan, rec: &Recording) -> anyhow::Result<RssReport> {
    let mut config = Config::default();
    config.daemon.stats_interval = Duration::from_millis(100);
    let total = (plan.rss_simulated_s * RATE_HZ) as u64;
    // A minute after the stream's last refit (it keeps its raw frames until then), if in range.
    let after_refits_at = config
        .window
        .refit_at_s
        .last()
        .map(|s| ((s + 60.0) * RATE_HZ) as u64)
        .filter(|&f| f < total);
    let (daemon, publisher) = Daemon::start(node, "rss", config)?;
    let marks = [Some((60.0 * RATE_HZ) as u64), after_refits_at];
    let mut samples: [Option<u64>; 2] = [None, None];
    let mut values = vec![0f32; rec.n_dims];
    let processed = |d: &Daemon| {
        d.stats()
            .and_then(|s| s.streams.first().map(|s| (s.processed, s.dropped)))
            .unwrap_or((0, 0))
    };
    // The RSS at each mark the daemon has processed, taken once.
    let sample = |samples: &mut [Option<u64>; 2], p: u64| -> anyhow::Result<()> {
        for (taken, mark) in samples.iter_mut().zip(marks) {
            if taken.is_none() && mark.is_some_and(|m| p >= m) {
                *taken = Some(report::rss_kib(daemon.pid())?);
            }
        }
        Ok(())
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
            sample(&mut samples, p)?;
            if p + 2 * chunk >= sent || node.wait(Duration::from_millis(20)).is_err() {
                break;
            }
        }
    }
    loop {
        let (p, _) = processed(&daemon);
        sample(&mut samples, p)?;
        if p >= total || node.wait(Duration::from_millis(20)).is_err() {
            break;
        }
    }
    let after_all = report::rss_kib(daemon.pid())?;
    daemon.stop()?;
    let first = samples[0].context("the daemon never processed a minute of frames")?;
    let after_refits = samples[1];
    Ok(RssReport {
        simulated_s: plan.rss_simulated_s,
        after_first_minute_kib: first,
        after_all_kib: after_all,
        growth_pct: (after_all as f64 / first as f64 - 1.0) * 100.0,
        after_refits_kib: after_refits,
        growth_after_refits_pct: after_refits.map(|r| (after_all as f64 / r as f64 - 1.0) * 100.0),
    })
}
