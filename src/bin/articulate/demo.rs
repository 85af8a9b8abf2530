//! `articulate demo`: daemon + replay of the bundled recording + live events + a summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::config::Config;
use articulate::formats::parse_csv;
use articulate::frame::Recording;
use articulate::ipc::ports::{self, EventSubscriber, FramePublisher, Svc};
use articulate::ipc::{Frame, UnitMotionEvent, monotonic_ns};
use articulate::metrics::{Span, unit_motion_scores};
use articulate::synth::Truth;
use iceoryx2::node::Node;

/// The bundled recording (see examples/data/README.md for its source and licence).
const BUNDLED_CSV: &str = include_str!("../../../examples/data/synthetic_units.csv");
/// Its ground truth (planted unit motions).
const BUNDLED_TRUTH: &str = include_str!("../../../examples/data/synthetic_units.truth.json");
/// The demo's configuration (the defaults plus streaming-chunker effort; see the file).
const DEMO_CONFIG: &str = include_str!("../../../examples/data/demo.toml");

/// Starts a daemon, replays a recording into it over iceoryx2, prints events and a summary.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Replay speed as a multiple of real time (0 = as fast as the daemon accepts; else in
    /// [0.001, 1000]).
    #[arg(long, default_value_t = 1.0, value_parser = crate::bounds::speed)]
    pub speed: f64,
    /// Another recording instead of the bundled one (CSV).
    #[arg(long)]
    pub file: Option<PathBuf>,
    /// Its frame rate in Hz, in [0.001, 100000].
    #[arg(long, default_value_t = 60.0, value_parser = crate::bounds::rate_hz)]
    pub file_rate: f64,
    /// Configuration for the daemon, over examples/data/demo.toml (the demo picks its own
    /// service names).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// examples/data/demo.toml, with the keys of `user` (if any) over it.
fn demo_config(
    user: Option<&std::path::Path>,
    overrides: impl FnOnce(&mut Config),
) -> anyhow::Result<Config> {
    let mut table: toml::Table = toml::from_str(DEMO_CONFIG).context("bundled demo.toml")?;
    if let Some(path) = user {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let over: toml::Table =
            toml::from_str(&text).with_context(|| format!("invalid config {}", path.display()))?;
        for (section, keys) in over {
            match (table.get_mut(&section), keys) {
                (Some(toml::Value::Table(t)), toml::Value::Table(k)) => t.extend(k),
                (_, v) => {
                    table.insert(section, v);
                }
            }
        }
    }
    Ok(Config::from_toml_str_with(
        &toml::to_string(&table)?,
        user.unwrap_or("examples/data/demo.toml".as_ref()),
        overrides,
    )?)
}

fn sigterm(pid: u32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (rec, truth) = match &args.file {
        Some(path) => (Recording::read(path)?, None),
        None => (
            parse_csv(BUNDLED_CSV, "examples/data/synthetic_units.csv".as_ref())?,
            Some(serde_json::from_str::<Truth>(BUNDLED_TRUTH).context("bundled truth")?),
        ),
    };
    let pid = std::process::id();
    let (config, config_path) = write_daemon_config(args, pid)?;

    let node = ports::node(&format!("articulate-demo-{pid}"))?;
    let events = EventSubscriber::new(&node, &config.ipc.events_service)?;
    let publisher = FramePublisher::new(&node, &config.ipc.frames_service)?;
    let mut daemon = Command::new(std::env::current_exe()?)
        .arg("daemon")
        .arg("--config")
        .arg(&config_path)
        .env(
            "ARTICULATE_LOG",
            std::env::var("ARTICULATE_LOG").unwrap_or_else(|_| "warn".into()),
        )
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start the daemon")?;
    if !await_daemon(&node, &publisher, &mut daemon, &config_path)? {
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "articulate demo: {} frames x {} channels at {} Hz, {}x real time ({:.0} s)",
        rec.n_frames(),
        rec.n_dims,
        args.file_rate,
        args.speed,
        if args.speed > 0.0 {
            rec.n_frames() as f64 / args.file_rate / args.speed
        } else {
            0.0
        }
    );
    let rate = args.file_rate;
    let mut got: Vec<UnitMotionEvent> = Vec::new();
    replay(args, &rec, &node, &events, &publisher, &mut got)?;
    // Let the daemon take the last frames, then stop it: it settles and flushes what it can.
    let _ = events.wait_and_drain(Duration::from_millis(300), |e| show(e, &mut got, rate));
    sigterm(daemon.id());
    while daemon.try_wait()?.is_none() {
        events.wait_and_drain(Duration::from_millis(20), |e| show(e, &mut got, rate))?;
    }
    events.drain(|e| show(e, &mut got, rate))?;
    let _ = std::fs::remove_file(&config_path);

    // Bout events are reported beside the occurrences; the table and the scores are of the
    // occurrences (as `eval --events` scores them).
    let (bouts, occurrences): (Vec<UnitMotionEvent>, Vec<UnitMotionEvent>) = got
        .iter()
        .partition(|e| e.kind() != articulate::chunk::EventKind::Occurrence);
    print_keywords(&occurrences, rate);
    let ended = bouts
        .iter()
        .filter(|e| e.kind() == articulate::chunk::EventKind::BoutEnded)
        .count();
    println!("{ended} repetition bouts");
    if let Some(truth) = truth {
        print_scores(&truth, &occurrences);
    }
    Ok(ExitCode::SUCCESS)
}

/// The daemon's configuration (see [`demo_config`]) on services of this process (`pid`) and
/// the recording's frame rate, written to a temporary file: the configuration and the file.
fn write_daemon_config(args: &Args, pid: u32) -> anyhow::Result<(Config, PathBuf)> {
    let config = demo_config(args.config.as_deref(), |c| {
        c.ipc.frames_service = format!("articulate-demo-{pid}/frames");
        c.ipc.events_service = format!("articulate-demo-{pid}/events");
        c.keywords.frame_rate_hz = args.file_rate;
    })?;
    let config_path = std::env::temp_dir().join(format!("articulate-demo-{pid}.toml"));
    std::fs::write(&config_path, toml::to_string(&config)?)
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    Ok((config, config_path))
}

/// Waits for the `daemon` to subscribe to the frames: true when it has, false when this
/// process was interrupted (the daemon is then stopped). An error, with `config_path`
/// removed, when the daemon exits or has not subscribed within 30 s.
fn await_daemon(
    node: &Node<Svc>,
    publisher: &FramePublisher,
    daemon: &mut Child,
    config_path: &Path,
) -> anyhow::Result<bool> {
    let waited = Instant::now();
    while publisher.n_subscribers() == 0 {
        if daemon.try_wait()?.is_some() || waited.elapsed() > Duration::from_secs(30) {
            let _ = std::fs::remove_file(config_path);
            bail!("the daemon did not come up");
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            sigterm(daemon.id());
            let _ = daemon.wait();
            return Ok(false);
        }
    }
    Ok(true)
}

/// Prints event `e` live (with `rate`, the frame rate in Hz) and keeps it in `got`.
fn show(e: &UnitMotionEvent, got: &mut Vec<UnitMotionEvent>, rate: f64) {
    println!(
        "  event {:>3}: {}",
        got.len(),
        crate::listen::describe(e, rate)
    );
    got.push(*e);
}

/// Sends the frames of `rec` to the daemon, at `args.speed` times real time (0: as fast as
/// it takes them), showing the events that come meanwhile ([`show`]); stops early when this
/// process is interrupted.
fn replay(
    args: &Args,
    rec: &Recording,
    node: &Node<Svc>,
    events: &EventSubscriber,
    publisher: &FramePublisher,
    got: &mut Vec<UnitMotionEvent>,
) -> anyhow::Result<()> {
    let rate = args.file_rate;
    let period_ns = 1e9 / args.file_rate;
    let t0 = monotonic_ns();
    let start = Instant::now();
    let mut values = vec![0f32; rec.n_dims];
    let mut interrupted = false;
    for t in 0..rec.n_frames() {
        if args.speed > 0.0 {
            let due = Duration::from_secs_f64(t as f64 / (args.file_rate * args.speed));
            while start.elapsed() < due {
                // Sleep on the events listener until the frame is due, printing events live.
                let left = due.saturating_sub(start.elapsed());
                events.wait_and_drain(left, |e| show(e, got, rate))?;
                if node.wait(Duration::ZERO).is_err() {
                    interrupted = true;
                    break;
                }
            }
        } else if t % 64 == 0 {
            events.drain(|e| show(e, got, rate))?;
            interrupted |= node.wait(Duration::ZERO).is_err();
        }
        if interrupted {
            break;
        }
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        let frame = Frame::new(0, t as u64, t0 + (t as f64 * period_ns) as u64, &values)?;
        if !publisher.send_delivered(node, &frame, Duration::from_secs(30))? {
            break;
        }
    }
    Ok(())
}

/// Prints a line per keyword of the occurrences `got` (its letters, count and durations in
/// seconds at `rate` Hz), then the numbers of occurrences and keywords.
fn print_keywords(got: &[UnitMotionEvent], rate: f64) {
    println!();
    println!("keyword  letters              count  mean s  min s  max s");
    let mut by_kw: BTreeMap<u32, (Vec<u32>, Vec<f64>)> = BTreeMap::new();
    for e in got {
        let d = (e.end_frame() - e.start_frame()) as f64 / rate;
        by_kw
            .entry(e.keyword_id())
            .or_insert_with(|| (e.letters().to_vec(), Vec::new()))
            .1
            .push(d);
    }
    for (kw, (letters, d)) in &by_kw {
        let l: Vec<String> = letters.iter().map(u32::to_string).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let min = d.iter().copied().fold(f64::INFINITY, f64::min);
        let max = d.iter().copied().fold(0.0, f64::max);
        println!(
            "{kw:>7}  {:<20} {:>5}  {mean:>6.2}  {min:>5.2}  {max:>5.2}",
            l.join(" "),
            d.len()
        );
    }
    println!("{} occurrences, {} keywords", got.len(), by_kw.len());
}

/// Prints how the occurrences `got` score against the planted unit motions of `truth`.
fn print_scores(truth: &Truth, got: &[UnitMotionEvent]) {
    let detected: Vec<Span> = got.iter().map(UnitMotionEvent::span).collect();
    let s = unit_motion_scores(&truth.planted_spans(), &detected, 0.5);
    println!(
        "against the {} planted unit motions (one-to-one, concordance >= 0.5): precision {:.2}, recall {:.2}, mean r_c {:.2}, {:.2} events per planted unit",
        s.segments,
        s.precision,
        s.recall,
        s.mean_rc,
        s.events as f64 / s.segments.max(1) as f64
    );
}
