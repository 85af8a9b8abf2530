//! The bridge phase (feature `bridge`): `articulate bridge` on loopback, as real processes,
//! the way `tests/integration/bridge.rs` runs them (peer mode, explicit `tcp/127.0.0.1`
//! endpoints for every zenoh peer, this process's included, multicast scouting off).
//!
//! 1. Frame hops: the `ipc_one_way_us` helper and receiver twice, straight (one service) and
//!    with the helper publishing into a rig bridge's frames service and the receiver on the
//!    frames service the daemon bridge publishes into; no daemon runs meanwhile.
//! 2. Events and losses: a daemon, a daemon bridge and a rig bridge; `articulate replay` of
//!    the bundled recording at 10x its rate on the rig, through both bridges. This process
//!    receives every event twice, straight from the daemon's events service (a thread of its
//!    own) and over zenoh from the daemon bridge (a zenoh callback), and records per event the
//!    second receive time minus the first. The replay's own count of frames sent, acknowledged,
//!    re-sent and lost, and the daemon's accepted and processed, show whether anything was lost.
//! 3. Throughput: another daemon, which fits no model during the passes (`window.fit_s` beyond
//!    them), so it acknowledges frames at the transport's pace; this process puts frames on
//!    zenoh for its daemon bridge (one bridge) or straight into its frames service, at most
//!    `in_flight` unacknowledged, and counts frames per second up to the last one's ack.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use articulate::ipc::ports::AckSubscriber;
use articulate::ipc::wire;
use articulate::online::EventRecord;
use zenoh::Wait;

use super::report::{BridgeReport, LosslessRun, ThroughputPass};
use super::*;

/// The bundled recording (`articulate demo`'s), replayed on the rig.
const BUNDLED_CSV: &str = include_str!("../../../../examples/data/synthetic_units.csv");
/// How fast the lossless runs replay it: 10x its 60 Hz.
const LOSSLESS_SPEED: f64 = 10.0;
/// The longest any wait of this phase may take before it fails (a guard, not a measure).
const GUARD: Duration = Duration::from_secs(60);

/// Sizes of the bridge phase.
#[derive(Debug, Clone, Copy)]
pub(super) struct BridgePlan {
    /// Frames of each one-way pass (straight, bridged), at 60 Hz.
    pub(super) hop_frames: u64,
    /// Replays of the bundled recording at 10x (one stream each).
    pub(super) lossless_runs: u32,
    /// Frames of each throughput pass, and passes of each kind (straight, bridged).
    pub(super) throughput_frames: u64,
    pub(super) throughput_passes: usize,
    /// Frames a throughput pass keeps unacknowledged at most.
    pub(super) in_flight: u64,
}

impl BridgePlan {
    pub(super) fn new(quick: bool) -> Self {
        if quick {
            Self {
                hop_frames: 150,
                lossless_runs: 1,
                throughput_frames: 20_000,
                throughput_passes: 1,
                in_flight: 2048,
            }
        } else {
            Self {
                hop_frames: 1800,
                lossless_runs: 3,
                throughput_frames: 200_000,
                throughput_passes: 2,
                in_flight: 2048,
            }
        }
    }
}

/// A TCP port free on loopback now (the kernel's pick; a bridge binds it right after).
fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")
        .context("cannot bind a loopback port")?
        .local_addr()?
        .port())
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// This process's zenoh peer: listens on a loopback port of its own, connects to `connect`.
fn session(connect: u16) -> anyhow::Result<zenoh::Session> {
    let c = crate::bridge::zenoh_session_config(
        None,
        "peer",
        false,
        &[endpoint(free_port()?)],
        &[endpoint(connect)],
    )?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the bench's zenoh session: {e}"))
}

/// A config file naming `frames` and `events` services, in `dir`.
fn services_config(dir: &Path, name: &str, frames: &str, events: &str) -> anyhow::Result<PathBuf> {
    let mut config = Config::default();
    config.ipc.frames_service = frames.into();
    config.ipc.events_service = events.into();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&config)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// An `articulate bridge` child, once it logged `bridge ready`.
struct BridgeChild {
    child: Child,
    role: &'static str,
}

impl BridgeChild {
    fn start(config: &Path, role: &'static str, args: &[String]) -> anyhow::Result<Self> {
        let mut child = Command::new(std::env::current_exe()?)
            .arg("bridge")
            .arg("--config")
            .arg(config)
            .args(["--role", role])
            .args(args)
            .env("ARTICULATE_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start the {role} bridge"))?;
        let stderr = child.stderr.take().context("the bridge's stderr")?;
        let (tx, rx) = crossbeam_channel::unbounded();
        // Drains the bridge's log for as long as it runs; the first lines say when it is ready.
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let mut seen = Vec::new();
        let deadline = Instant::now() + GUARD;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) if line.contains("bridge ready") => break,
                Ok(line) => seen.push(line),
                Err(_) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    bail!("the {role} bridge did not come up: {}", seen.join(" | "));
                }
            }
        }
        Ok(Self { child, role })
    }

    /// SIGTERM; its counters (the JSON line it prints at exit).
    fn stop(mut self) -> anyhow::Result<serde_json::Value> {
        sigterm(self.child.id());
        let mut out = String::new();
        if let Some(mut stdout) = self.child.stdout.take() {
            stdout.read_to_string(&mut out)?;
        }
        let status = self.child.wait()?;
        if !status.success() {
            bail!("the {} bridge exited with {status}", self.role);
        }
        let last = out.lines().last().unwrap_or_default();
        serde_json::from_str(last)
            .with_context(|| format!("the {} bridge's counters: {last:?}", self.role))
    }
}

impl Drop for BridgeChild {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            sigterm(self.child.id());
            let _ = self.child.wait();
        }
    }
}

/// This run's host names, the daemon's and the capture's. They are the process's own, so a
/// bench and another process's bridges on loopback (a test's, another bench's) that reach
/// each other's zenoh peers put and take none of each other's keys.
fn hosts() -> (String, String) {
    let pid = std::process::id();
    (format!("bench_{pid}_lab"), format!("bench_{pid}_rig"))
}

/// The daemon bridge of `config` listening on `port`, taking the rig host's frames.
fn lab_bridge(config: &Path, port: u16) -> anyhow::Result<BridgeChild> {
    let (lab, rig) = hosts();
    let args = ["--host", &lab, "--from", &rig, "--listen", &endpoint(port)];
    BridgeChild::start(config, "daemon", &args.map(String::from))
}

/// The rig bridge of `config`, listening on a loopback port of its own, connecting to `port`.
fn rig_bridge(config: &Path, port: u16) -> anyhow::Result<BridgeChild> {
    let listen = endpoint(free_port()?);
    let (lab, rig) = hosts();
    let args = [
        "--host",
        &rig,
        "--from",
        &lab,
        "--listen",
        &listen,
        "--connect",
        &endpoint(port),
    ];
    BridgeChild::start(config, "rig", &args.map(String::from))
}

pub(super) fn bridge_phase(node: &Node<Svc>, plan: &BridgePlan) -> anyhow::Result<BridgeReport> {
    let base = format!("articulate-bench-{}-bridge", std::process::id());
    // Not the bridge daemons' own directories (`Daemon::start` names them after their phase).
    let dir = std::env::temp_dir().join(format!("{base}s"));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let out = measure(node, plan, &base, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    out
}

fn measure(
    node: &Node<Svc>,
    plan: &BridgePlan,
    base: &str,
    dir: &Path,
) -> anyhow::Result<BridgeReport> {
    let rig_frames = format!("{base}-rig/frames");
    let rig = services_config(dir, "rig", &rig_frames, &format!("{base}-rig/events"))?;

    // 1. Frame hops, no daemon: straight, then through the rig bridge and the daemon bridge.
    let frame_straight_us = one_way(
        node,
        &format!("{base}-straight/frames"),
        &format!("{base}-straight/frames"),
        plan.hop_frames,
        RATE_HZ,
    )?;
    let hops_frames = format!("{base}-hops/frames");
    let hops = services_config(dir, "hops", &hops_frames, &format!("{base}-hops/events"))?;
    let port = free_port()?;
    let lab = lab_bridge(&hops, port)?;
    let rig_side = rig_bridge(&rig, port)?;
    let frame_bridged_us = one_way(node, &rig_frames, &hops_frames, plan.hop_frames, RATE_HZ)?;
    rig_side.stop()?;
    lab.stop()?;

    // 2. Events through the daemon bridge and nothing lost through both, at 10x.
    let (lossless, event_hop, events) = events_and_losses(node, plan, dir, &rig)?;

    // 3. Throughput through one bridge against straight.
    let (throughput, throughput_undelivered) = throughput(node, plan, dir)?;
    let median = |bridged: bool| {
        let mut v: Vec<f64> = throughput
            .iter()
            .filter(|p| p.bridged == bridged)
            .map(|p| p.frames_per_s)
            .collect();
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => 0.0,
            n if n % 2 == 1 => v[n / 2],
            n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
        }
    };
    let ratio = median(true) / median(false);
    Ok(BridgeReport {
        frame_straight_us,
        frame_bridged_us,
        event_hop_us: event_hop
            .percentiles(1e3)
            .context("no event crossed the bridge")?,
        events_iceoryx2: events.0,
        events_zenoh: events.1,
        events_matched: event_hop.len(),
        lossless,
        throughput_in_flight: plan.in_flight,
        throughput,
        throughput_ratio: ratio,
        throughput_undelivered,
    })
}

/// The guard of `m`, also after a thread panicked holding it (the maps stay consistent).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Receive times of events by (stream, number).
type Arrivals = Arc<Mutex<BTreeMap<(u32, u64), u64>>>;

/// Phase 2: the lossless runs, with every event received both ways. Returns the runs, the
/// per-event hop latencies and the events received (straight, over zenoh).
fn events_and_losses(
    node: &Node<Svc>,
    plan: &BridgePlan,
    dir: &Path,
    rig: &Path,
) -> anyhow::Result<(Vec<LosslessRun>, Latency, (u64, u64))> {
    let csv = dir.join("synthetic_units.csv");
    std::fs::write(&csv, BUNDLED_CSV).with_context(|| format!("cannot write {}", csv.display()))?;
    let n_frames = BUNDLED_CSV.lines().count() as u64 - 1;
    // The demo's daemon: its ring holds the whole recording.
    let mut config = Config::default();
    config.daemon.ring_frames = 16384;
    let (daemon, _publisher) = Daemon::start(node, "bridge", config)?;
    let lab_config = services_config(dir, "lab", &daemon.frames, &daemon.events)?;
    let port = free_port()?;
    let lab = lab_bridge(&lab_config, port)?;

    // Straight: a thread of its own with its own node, sleeping on the events listener.
    let straight: Arrivals = Arc::default();
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let receiver = {
        let (arrivals, stop, service) = (straight.clone(), stop.clone(), daemon.events.clone());
        std::thread::Builder::new()
            .name("events-straight".into())
            .spawn(move || -> anyhow::Result<()> {
                let node = ports::node(&format!("articulate-bench-{}-ev", std::process::id()))?;
                let sub = EventSubscriber::new(&node, &service)?;
                let _ = ready_tx.send(());
                while !stop.load(Ordering::Relaxed) {
                    sub.wait_and_drain(Duration::from_millis(20), |e| {
                        let now = monotonic_ns();
                        let mut a = lock(&arrivals);
                        a.insert((e.stream_id(), e.event_sequence()), now);
                    })?;
                }
                Ok(())
            })?
    };
    ready_rx
        .recv_timeout(GUARD)
        .context("the straight events receiver did not start")?;
    // Over zenoh: stamped in zenoh's callback, as soon as the sample is decoded.
    let zsession = session(port)?;
    let over_zenoh: Arrivals = Arc::default();
    let malformed = Arc::new(AtomicBool::new(false));
    let _sub = {
        let (arrivals, malformed) = (over_zenoh.clone(), malformed.clone());
        zsession
            .declare_subscriber(format!("articulate/{}/events/*", hosts().0))
            .callback(move |s| {
                let now = monotonic_ns();
                match serde_json::from_slice::<EventRecord>(&s.payload().to_bytes()) {
                    Ok(EventRecord {
                        stream,
                        event: Some(n),
                        ..
                    }) => {
                        lock(&arrivals).insert((stream, n), now);
                    }
                    _ => malformed.store(true, Ordering::Relaxed),
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh: cannot subscribe to events: {e}"))?
    };
    let rig_side = rig_bridge(rig, port)?;

    let mut runs = Vec::new();
    for stream in 0..plan.lossless_runs {
        runs.push(lossless_run(&csv, rig, stream, n_frames)?);
    }
    // Every event of the acknowledged frames was published before their acks: wait until the
    // zenoh side has as many as the straight side.
    let deadline = Instant::now() + GUARD;
    loop {
        let (a, b) = (lock(&straight).len(), lock(&over_zenoh).len());
        if a == b || Instant::now() > deadline || node.wait(Duration::from_millis(20)).is_err() {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the straight events receiver panicked"))??;
    let rig_counts = rig_side.stop()?;
    let lab_counts = lab.stop()?;
    let stats = daemon.stop()?;
    if malformed.load(Ordering::Relaxed) {
        bail!("an event record over zenoh did not parse");
    }
    for run in &mut runs {
        if let Some(s) = stats.streams.iter().find(|s| s.stream == run.stream) {
            run.daemon_accepted = s.accepted;
            run.daemon_processed = s.processed;
            run.daemon_lost = s.lost;
            run.daemon_dropped = s.dropped;
        }
    }
    if let Some(run) = runs.first_mut() {
        run.bridges = Some(serde_json::json!({ "daemon": lab_counts, "rig": rig_counts }));
    }
    let (straight, over_zenoh) = (lock(&straight).clone(), lock(&over_zenoh).clone());
    let mut hop = Latency::new();
    for (key, t) in &straight {
        if let Some(z) = over_zenoh.get(key) {
            hop.record_ns(z.saturating_sub(*t));
        }
    }
    let counts = (straight.len() as u64, over_zenoh.len() as u64);
    Ok((runs, hop, counts))
}

/// `articulate replay` of `csv` on the rig as stream `stream`, at 10x: its figures.
fn lossless_run(csv: &Path, rig: &Path, stream: u32, n_frames: u64) -> anyhow::Result<LosslessRun> {
    let out = Command::new(std::env::current_exe()?)
        .arg("replay")
        .arg(csv)
        .arg("--config")
        .arg(rig)
        .args(["--speed", &LOSSLESS_SPEED.to_string()])
        .args(["--stream", &stream.to_string(), "--wait-s", "60"])
        .env("ARTICULATE_LOG", "warn")
        .stdin(Stdio::null())
        .output()
        .context("cannot run the replay")?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!(
            "the replay through the bridges failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    // "sent N frames of ..." and "acknowledged N frames up to ...; ... re-sent R, lost L".
    let number_after = |word: &str| -> Option<u64> {
        let at = text.find(word)? + word.len();
        text[at..]
            .split_whitespace()
            .next()?
            .trim_end_matches(',')
            .parse()
            .ok()
    };
    let field = |word: &str| {
        number_after(word).with_context(|| format!("no {word:?} in the replay's output: {text}"))
    };
    Ok(LosslessRun {
        stream,
        frames: n_frames,
        speed: LOSSLESS_SPEED,
        sent: field("sent ")?,
        acknowledged: field("acknowledged ")?,
        resent: field("re-sent ")?,
        lost: field("lost ")?,
        daemon_accepted: 0,
        daemon_processed: 0,
        daemon_lost: 0,
        daemon_dropped: 0,
        bridges: None,
    })
}

/// How a throughput pass moves frames to the daemon and hears its acks.
enum Route<'a> {
    Straight {
        publisher: &'a FramePublisher,
        acks: &'a AckSubscriber,
    },
    Bridged {
        publisher: zenoh::pubsub::Publisher<'a>,
        acks: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    },
}

/// Phase 3: frames/s through one bridge against straight, on a daemon that fits no model.
fn throughput(
    node: &Node<Svc>,
    plan: &BridgePlan,
    dir: &Path,
) -> anyhow::Result<(Vec<ThroughputPass>, u64)> {
    let mut config = Config::default();
    config.daemon.ring_frames = 16384;
    // No model during the passes (each stream's fit waits for more frames than a pass
    // sends): the daemon acknowledges at the pace frames reach it.
    config.window.fit_s = (plan.throughput_frames + 1) as f64 / config.keywords.frame_rate_hz;
    config.window.refit_at_s = Vec::new();
    let (daemon, publisher) = Daemon::start(node, "bridge-rate", config)?;
    let lab_config = services_config(dir, "rate", &daemon.frames, &daemon.events)?;
    let port = free_port()?;
    let lab = lab_bridge(&lab_config, port)?;
    let zsession = session(port)?;
    let acks = AckSubscriber::new(node, &daemon.frames)?;
    let rec = Synthetic::generate(&SynthSpec::default()).recording;
    let mut passes = Vec::new();
    for i in 0..plan.throughput_passes {
        for bridged in [false, true] {
            let stream = 100 + 2 * i as u32 + u32::from(bridged);
            let path = if bridged {
                let publisher = zsession
                    .declare_publisher(format!("articulate/{}/frames/{stream}", hosts().1))
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .wait()
                    .map_err(|e| anyhow::anyhow!("zenoh: cannot declare a publisher: {e}"))?;
                let acks = zsession
                    .declare_subscriber(format!("articulate/{}/acks/{stream}", hosts().0))
                    .with(zenoh::handlers::FifoChannel::new(65536))
                    .wait()
                    .map_err(|e| anyhow::anyhow!("zenoh: cannot subscribe to acks: {e}"))?;
                // The daemon bridge's subscription must be known before the first put.
                let deadline = Instant::now() + GUARD;
                while !publisher
                    .matching_status()
                    .wait()
                    .map_err(|e| anyhow::anyhow!("zenoh: matching status: {e}"))?
                    .matching()
                {
                    if Instant::now() > deadline || node.wait(Duration::from_millis(5)).is_err() {
                        bail!("the daemon bridge never subscribed to the bench's frames");
                    }
                }
                Route::Bridged { publisher, acks }
            } else {
                Route::Straight {
                    publisher: &publisher,
                    acks: &acks,
                }
            };
            passes.push(pass(node, &path, &rec, stream, plan)?);
        }
    }
    let lab_counts = lab.stop()?;
    daemon.stop()?;
    // Frames the daemon took for over a second are held back and sent again when it asks (the
    // passes above only end when every frame was processed): counted and reported, as a pass
    // that contains such a stall is slower, rather than ending the whole bench.
    let undelivered = lab_counts["frames_undelivered"].as_u64().with_context(|| {
        format!("no frames_undelivered in the daemon bridge's counters: {lab_counts}")
    })?;
    if undelivered != 0 {
        tracing::warn!(
            undelivered,
            "the daemon bridge held frames back past its publisher's limit during the throughput passes"
        );
    }
    Ok((passes, undelivered))
}

/// One throughput pass: `plan.throughput_frames` frames of `stream`, at most
/// `plan.in_flight` ahead of the daemon's last ack, timed from the first send to the last ack.
fn pass(
    node: &Node<Svc>,
    path: &Route<'_>,
    rec: &Recording,
    stream: u32,
    plan: &BridgePlan,
) -> anyhow::Result<ThroughputPass> {
    let n = plan.throughput_frames;
    let mut values = vec![0f32; rec.n_dims];
    // Frames the daemon has processed: one past the latest PROGRESS's `processed`.
    let done = std::cell::Cell::new(0u64);
    let note = |ack: &articulate::ipc::FrameAck| {
        if ack.stream_id() == stream
            && let Some(p) = ack.processed()
        {
            done.set(done.get().max(p + 1));
        }
    };
    let start = Instant::now();
    let mut sent = 0u64;
    let mut last_progress = (Instant::now(), 0u64);
    while done.get() < n {
        while sent < n && sent - done.get().min(sent) < plan.in_flight {
            fill_frame(rec, stream, sent, &mut values);
            let frame = Frame::new(stream, sent, monotonic_ns(), &values)?;
            match path {
                Route::Straight { publisher, .. } => {
                    if publisher.send(&frame)? == 0 {
                        bail!("the daemon took no frame of throughput stream {stream}");
                    }
                }
                Route::Bridged { publisher, .. } => publisher
                    .put(wire::bytes_of(&frame).to_vec())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("zenoh: put: {e}"))?,
            }
            sent += 1;
        }
        match path {
            Route::Straight { acks, .. } => {
                acks.wait_and_drain(Duration::from_millis(100), note)?;
            }
            Route::Bridged { acks, .. } => {
                let take = |s: zenoh::sample::Sample| {
                    if let Some(ack) = wire::decode_ack(&s.payload().to_bytes(), stream) {
                        note(&ack);
                    }
                };
                if let Some(s) = acks
                    .recv_timeout(Duration::from_millis(100))
                    .map_err(|e| anyhow::anyhow!("zenoh: acks: {e}"))?
                {
                    take(s);
                }
                while let Ok(Some(s)) = acks.try_recv() {
                    take(s);
                }
            }
        }
        if done.get() > last_progress.1 {
            last_progress = (Instant::now(), done.get());
        } else if last_progress.0.elapsed() > GUARD {
            bail!(
                "throughput stream {stream} stalled at {} of {n} frames acknowledged",
                done.get()
            );
        }
        if node.wait(Duration::ZERO).is_err() {
            bail!("interrupted");
        }
    }
    let secs = start.elapsed().as_secs_f64();
    Ok(ThroughputPass {
        bridged: matches!(path, Route::Bridged { .. }),
        stream,
        frames: n,
        seconds: secs,
        frames_per_s: n as f64 / secs,
    })
}
