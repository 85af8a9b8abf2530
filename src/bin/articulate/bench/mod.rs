//! `articulate bench [--json] [--quick]`: latency and throughput over real iceoryx2 processes.
//!
//! Phases (each with its own service names, `articulate-bench-<pid>-<phase>/...`):
//! 1. `ipc_one_way_us`: a child process (this binary, hidden `--helper-publish`) publishes frames
//!    stamped with CLOCK_MONOTONIC at send; this process sleeps in a WaitSet and records
//!    receive - stamp. The reference for 2.
//! 2. `ingest_us` and `event_ms`: a daemon child with `daemon.latency_stats`; this process
//!    publishes several concurrent streams (synthetic recordings with planted unit motions, one
//!    seed each, at 60 Hz; stamps = send time), remembers the send time of every frame
//!    ([`SendLog`], `send_log.rs`) and subscribes to events in a WaitSet. The daemon records
//!    accept - stamp (ingest); this process records, per event received before the daemon is
//!    stopped, receive time - send time of the event's `decided_frame` (`event_ms`, the daemon's
//!    own cost) and of its last frame (`event_total_ms`, with the settle delay). The daemon's
//!    own event hook (deciding frame's stamp -> hand-over to its publisher) is the breakdown.
//!    The same phase again with autoregressive states (`emissions`): beside the Gaussian
//!    run's, each family's event latency and the daemon's CPU time per 60 Hz stream.
//! 3. `streams_sustained`: one daemon with the default model config; streams are added (each
//!    pre-filled to a full window at high rate), then all active streams run at 60 Hz while the
//!    backlog (accepted - processed - dropped) is sampled from the stats file; the count steps up
//!    while the backlog does not grow and nothing is dropped ([`search::step_up`]).
//! 4. `sweep_ms`: blocked Gibbs sweeps in this process over a grid of T, L, D.
//! 5. RSS: a daemon fed one stream as fast as it processes, for a simulated hour (quick: 3
//!    minutes); VmRSS after the first simulated minute and at the end.
//! 6. Built with the feature `bridge`: `articulate bridge` on loopback (`bridge.rs`): frame
//!    one-way latency through a rig bridge and a daemon bridge against straight, per event the
//!    hop the daemon bridge adds, the bundled recording at 10x through both bridges with its
//!    losses counted, and frames/s through one bridge against straight.
//!
//! This file holds the command (its flags, the plan, the table); `phases.rs` the phases,
//! `process.rs` the child processes they drive, `search.rs` the step-up search and its
//! ring-growth test, `send_log.rs` the event latency bookkeeping and `report.rs` the report
//! with what it reads from /proc.

use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::config::Config;
use articulate::daemon::Stats;
use articulate::frame::{self, FrameIndex, Recording};
use articulate::ipc::ports::{self, EventSubscriber, FramePublisher, Svc};
use articulate::ipc::{Frame, monotonic_ns};
use articulate::latency::{Latency, Percentiles};
use articulate::model::{Priors, StickyHdpHmm};
use articulate::synth::{SynthSpec, Synthetic};
use iceoryx2::prelude::*;

#[cfg(feature = "bridge")]
mod bridge;
mod phases;
mod process;
mod report;
mod search;
mod send_log;
use phases::*;
use process::*;
use report::{Report, RssReport, SweepCell};
use search::StepPlan;
use send_log::SendLog;

/// Measures latency and throughput of the daemon over real iceoryx2 processes.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print the report as JSON (instead of the table).
    #[arg(long)]
    pub json: bool,
    /// A short run (1-2 minutes) for CI smoke use; figures are indicative only.
    #[arg(long)]
    pub quick: bool,
    /// Internal: publish `--helper-count` stamped frames at `--helper-rate` Hz on this service.
    #[arg(long, hide = true)]
    pub helper_publish: Option<String>,
    /// Internal: frames the helper publishes.
    #[arg(long, hide = true, default_value_t = 0)]
    pub helper_count: u64,
    /// Internal: the helper's rate, Hz.
    #[arg(long, hide = true, default_value_t = 60.0, value_parser = crate::bounds::rate_hz)]
    pub helper_rate: f64,
    /// Experiments: run only the bridge phase and print its figures as JSON.
    #[arg(long, hide = true)]
    pub bridge_only: bool,
    /// Experiments: run only the latency phases (ipc_one_way, ingest and events) and print
    /// their figures as JSON.
    #[arg(long, hide = true)]
    pub latency_only: bool,
    /// Experiments: concurrent streams of the event phase.
    #[arg(long, hide = true)]
    pub event_streams: Option<usize>,
    /// Experiments: length of each event-phase stream, s, published at real time.
    #[arg(long, hide = true, value_parser = crate::bounds::seconds)]
    pub event_seconds: Option<f64>,
    /// Experiments: `daemon.workers` of the event phase's daemon (default: the config's).
    #[arg(long, hide = true)]
    pub daemon_workers: Option<usize>,
    /// Experiments: run only the streams phase and print its figures as JSON.
    #[arg(long, hide = true)]
    pub streams_only: bool,
    /// Experiments: the config of the streams phase's daemon (default: the built-in one; the
    /// phase's own stats interval and stream limit apply over it), e.g. `[model] emission =
    /// "ar"`.
    #[arg(long, hide = true)]
    pub streams_config: Option<std::path::PathBuf>,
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
    /// The speed of the event phase's runs with a `state_dir` (journal on and off).
    durability_speed: f64,
    /// The config of the streams phase's daemon.
    streams_config: articulate::config::Config,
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
                durability_speed: 4.0,
                streams_config: articulate::config::Config::default(),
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
                durability_speed: 2.0,
                streams_config: articulate::config::Config::default(),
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
        if let Some(path) = &args.streams_config {
            plan.streams_config = articulate::config::Config::load(path)?;
        }
        Ok(plan)
    }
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
    if let Some(p) = &r.ipc_one_way_under_load_us {
        println!("{}", row(" under load", p));
    }
    println!("{}", row("ingest_us", &r.ingest_us));
    println!("{}", row("event_ms", &r.event_ms));
    println!("{}", row("event_total_ms", &r.event_total_ms));
    println!("{}", row(" daemon part", &r.event_daemon_ms));
    println!(
        "events: {} streams x {:.0} s at {:.0} Hz, {} unattributed",
        r.event_streams, r.event_stream_s, r.event_rate_hz, r.event_unattributed
    );
    for g in &r.guarantees {
        let on = if g.journal { "on" } else { "off" };
        println!(
            "with a state_dir, checkpoints every 1 s, journal {on} ({} events):",
            g.events
        );
        println!("{}", row(" ingest_us", &g.ingest_us));
        println!("{}", row(" daemon part", &g.event_daemon_ms));
    }
    for e in &r.emissions {
        println!(
            "{} states: {:.3} of a core per 60 Hz stream ({:.1} s CPU for {:.0} s of streams)",
            e.emission, e.cores_per_stream, e.daemon_cpu_s, e.stream_s
        );
        println!("{}", row(" event_ms", &e.event_ms));
        println!("{}", row(" daemon part", &e.event_daemon_ms));
    }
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
    if let Some(b) = &r.bridge {
        print_bridge(b);
    }
    println!(
        "rss_kib after 60 s {} / after {:.0} s {} ({:+.1} %)",
        r.rss.after_first_minute_kib, r.rss.simulated_s, r.rss.after_all_kib, r.rss.growth_pct
    );
    if let (Some(kib), Some(pct)) = (r.rss.after_refits_kib, r.rss.growth_after_refits_pct) {
        println!("rss_kib a minute after the last refit {kib} -> at the end ({pct:+.1} %)");
    }
}

fn print_bridge(b: &report::BridgeReport) {
    println!("bridge (loopback):");
    println!("{}", row(" frame straight", &b.frame_straight_us));
    println!("{}", row(" frame 2 bridges", &b.frame_bridged_us));
    println!(
        " frame p50 / p99 through 2 bridges: {:.1}x / {:.1}x straight",
        b.frame_bridged_us.p50 / b.frame_straight_us.p50,
        b.frame_bridged_us.p99 / b.frame_straight_us.p99
    );
    println!("{}", row(" event hop us", &b.event_hop_us));
    println!(
        " events: {} straight, {} over zenoh, {} on both",
        b.events_iceoryx2, b.events_zenoh, b.events_matched
    );
    for l in &b.lossless {
        println!(
            " {} frames at {}x, stream {}: sent {} acknowledged {} re-sent {} lost {}; daemon \
             accepted {} processed {} lost {} dropped {}",
            l.frames,
            l.speed,
            l.stream,
            l.sent,
            l.acknowledged,
            l.resent,
            l.lost,
            l.daemon_accepted,
            l.daemon_processed,
            l.daemon_lost,
            l.daemon_dropped
        );
    }
    for p in &b.throughput {
        println!(
            " {:<8} {:>7} frames {:>6.2} s {:>8.0} frames/s",
            if p.bridged { "1 bridge" } else { "straight" },
            p.frames,
            p.seconds,
            p.frames_per_s
        );
    }
    println!(
        " frames/s through 1 bridge / straight: {:.2} ({} in flight; {} frames held back and sent again)",
        b.throughput_ratio, b.throughput_in_flight, b.throughput_undelivered
    );
}

/// The bridge phase, in a build with the feature.
#[cfg(feature = "bridge")]
fn bridge_phase(node: &Node<Svc>, quick: bool) -> anyhow::Result<Option<report::BridgeReport>> {
    bridge::bridge_phase(node, &bridge::BridgePlan::new(quick)).map(Some)
}

/// No bridge phase in a build without the feature.
#[cfg(not(feature = "bridge"))]
fn bridge_phase(_: &Node<Svc>, _: bool) -> anyhow::Result<Option<report::BridgeReport>> {
    Ok(None)
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(service) = &args.helper_publish {
        return helper_publish(service, args.helper_count, args.helper_rate);
    }
    let started = Instant::now();
    let plan = Plan::from_args(args)?;
    let load = report::load_avg();
    let node = ports::node(&format!("articulate-bench-{}", std::process::id()))?;
    let rec = Synthetic::generate(&SynthSpec::default()).recording;
    let phase = |name: &str| tracing::info!("bench phase: {name}");
    if args.bridge_only {
        phase("bridge");
        let b = bridge_phase(&node, args.quick)?
            .context("this articulate was built without the bridge feature")?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&b)?);
        } else {
            print_bridge(&b);
        }
        return Ok(ExitCode::SUCCESS);
    }
    if args.streams_only {
        phase("streams_sustained");
        let streams = streams_sustained(&node, &plan, &rec)?;
        let v = serde_json::json!({
            "load_avg_start": load,
            "load_avg_end": report::load_avg(),
            "streams_config": args.streams_config,
            "streams_sustained": streams.sustained,
            "streams_probes": streams.probes,
            "wall_s": started.elapsed().as_secs_f64(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    phase("ipc_one_way");
    let ipc = ipc_one_way(&node, &plan)?;
    phase("ingest and events, with the raw reference under the same load");
    // The raw one-way latency again, on a thread of its own, while the event phase's daemon
    // models its streams (from the end of their 20 s fit on): the reference for the ingest tail
    // under the same load.
    let loaded = {
        let (frames, rate) = (plan.ipc_frames, plan.ipc_rate_hz);
        let after_fit = Duration::from_secs_f64(20.0 / plan.event_speed);
        std::thread::Builder::new()
            .name("raw-under-load".into())
            .spawn(move || -> anyhow::Result<Percentiles> {
                std::thread::sleep(after_fit);
                let node = ports::node(&format!("articulate-bench-{}-loaded", std::process::id()))?;
                raw_one_way(&node, "loaded", frames, rate)
            })?
    };
    let events = ingest_and_events(&node, &plan, Durability::None, plan.event_speed)?;
    let ipc_under_load = loaded
        .join()
        .map_err(|_| anyhow::anyhow!("the raw-under-load thread panicked"))??;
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
            "load_avg_end": report::load_avg(),
            "event_streams": plan.event_streams,
            "event_frames": plan.event_frames,
            "daemon_workers": plan.event_workers,
            "ipc_one_way_us": ipc,
            "ipc_one_way_under_load_us": ipc_under_load,
            "ingest_us": events.ingest,
            "event_ms": event_ms,
            "event_daemon_ms": events.daemon_event,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    phase("ingest and events with a state_dir, journal on and off");
    let mut guarantees = Vec::new();
    for journal in [true, false] {
        let durability = Durability::StateDir { journal };
        let e = ingest_and_events(&node, &plan, durability, plan.durability_speed)?;
        guarantees.push(report::GuaranteeCost {
            journal,
            ingest_us: e.ingest,
            event_daemon_ms: e.daemon_event,
            events: e.daemon_event.n,
        });
    }
    phase("ingest and events with autoregressive states");
    let ar = events_with_ar(&node, &plan, plan.event_speed)?;
    let stream_s = plan.event_streams as f64 * plan.event_frames as f64 / RATE_HZ;
    let emissions =
        [("gaussian", &events), ("ar", &ar)]
            .into_iter()
            .map(|(emission, e)| -> anyhow::Result<report::EmissionCost> {
                let cpu = e
                    .daemon_cpu_s
                    .context("cannot read the daemon's CPU time from /proc")?;
                Ok(report::EmissionCost {
                    emission: emission.into(),
                    event_ms: e.log.event().percentiles(1e6).with_context(|| {
                        format!("no event of the {emission} daemon was received")
                    })?,
                    event_daemon_ms: e.daemon_event,
                    daemon_cpu_s: cpu,
                    stream_s,
                    cores_per_stream: cpu / stream_s,
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
    phase("bridge");
    let bridge = bridge_phase(&node, args.quick)?;
    phase("streams_sustained");
    let streams = streams_sustained(&node, &plan, &rec)?;
    phase("sweep grid");
    let sweep = sweep_grid(&plan)?;
    phase("rss");
    let rss = rss(&node, &plan, &rec)?;
    let report = Report {
        quick: args.quick,
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu: report::cpu_model(),
        load_avg_start: load,
        ipc_one_way_us: ipc,
        ipc_one_way_under_load_us: Some(ipc_under_load),
        ingest_us: events.ingest,
        event_ms,
        event_total_ms,
        event_daemon_ms: events.daemon_event,
        event_streams: plan.event_streams,
        event_stream_s: plan.event_frames as f64 / RATE_HZ,
        event_rate_hz: RATE_HZ * plan.event_speed,
        event_unattributed: events.log.unattributed(),
        guarantees,
        emissions,
        streams_sustained: streams.sustained,
        streams_probes: streams.probes,
        sweep_ms: sweep,
        rss,
        bridge,
        wall_s: started.elapsed().as_secs_f64(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(ExitCode::SUCCESS)
}
