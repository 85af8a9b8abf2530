//! `articulate bridge`: the daemon's events and frames across hosts, over zenoh (feature
//! `bridge`; docs/ipc.md, "Across hosts").
//!
//! Keys: `articulate/<host>/events/<stream>` (JSON, the record of `listen --json`; with
//! `--raw-events` also the payload bytes on `.../<stream>/raw`; with `--ros2` also a CDR-encoded
//! ROS 2 message on `articulate/<host>/keyword_events`, `articulate::ipc::ros2`), `articulate/<host>/frames/<stream>`
//! (the frame payload's bytes, or a JSON frame) and `articulate/<host>/acks/<stream>` (the ack
//! payload's bytes). The second chunk names the host that puts the sample.
//!
//! - `--role daemon` (the daemon's host): the daemon's events out; frames of other hosts in,
//!   into the daemon's frames service with its wake-up; the daemon's acks out.
//! - `--role rig` (a capture host): the frames local captures (`replay`, `ReliablePublisher`,
//!   the Python `FramePublisher`) publish, out; the remote daemon's acks in, into the local acks
//!   service. The rig's captures see the remote daemon as if it were local, so the
//!   exactly-once protocol (docs/ipc.md) covers the hops: a frame lost with a killed bridge is
//!   asked for again.
//!
//! One thread per direction, each with its own iceoryx2 node; per stream, samples go through
//! one thread and one zenoh publisher in order. Bad input from zenoh is refused and counted,
//! never fatal; the counters print as one JSON line on standard output at exit.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use articulate::config::Config;
use articulate::ipc::ports::{self, EventSubscriber, FramePublisher, FrameSubscriber, Sender};
use articulate::ipc::ros2;
use articulate::ipc::wire::{self, FrameGate, Refusal};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::bounds;

/// Which side of the network this bridge serves.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The daemon's host: its events out, remote frames in, its acks out.
    Daemon,
    /// A capture host: local frames out, the remote daemon's acks in.
    Rig,
}

/// Carries the daemon's events and frames across hosts over zenoh (docs/ipc.md, "Across hosts").
#[derive(clap::Args, Debug)]
pub struct Args {
    /// `daemon` on the daemon's host, `rig` on a capture host.
    #[arg(long, value_enum, default_value_t = Role::Daemon)]
    pub role: Role,
    /// This host's name in the keys it puts (default: the host name).
    #[arg(long)]
    pub host: Option<String>,
    /// Hosts whose frames (role daemon) or acks (role rig) to take: one key chunk, `*` = any.
    #[arg(long, default_value = "*")]
    pub from: String,
    /// A zenoh endpoint to listen on, e.g. `tcp/0.0.0.0:7447` (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// A zenoh endpoint to connect to, e.g. `tcp/192.168.1.20:7447` (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// zenoh mode: `peer` or `client` (of a zenoh router).
    #[arg(long, default_value = "peer", value_parser = ["peer", "client"])]
    pub mode: String,
    /// Find peers by multicast scouting too (off: only the endpoints given).
    #[arg(long)]
    pub multicast: bool,
    /// A zenoh configuration file (JSON5); the options above override its keys.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Also put each event's payload bytes (docs/ipc.md layout) on `.../events/<stream>/raw`.
    #[arg(long)]
    pub raw_events: bool,
    /// Role daemon: also put each event as a CDR-encoded ROS 2 message
    /// `articulate_msgs/msg/KeywordEvent` (clients/ros2) on `articulate/<host>/keyword_events`,
    /// the key zenoh-bridge-ros2dds carries the topic `/articulate/<host>/keyword_events` on
    /// (the host must then be a ROS 2 name token: letters, digits, `_`, no leading digit).
    #[arg(long)]
    pub ros2: bool,
    /// Role rig: seconds to wait for a remote bridge to subscribe to this host's frames before
    /// taking any (exit 2 if none does; 0 = do not wait; at most 86400).
    #[arg(long, default_value_t = 30.0, value_parser = bounds::seconds)]
    pub wait_s: f64,
    /// Configuration file (`[ipc]` service names).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// How long a thread sleeps before it looks at the stop flag again.
const POLL: Duration = Duration::from_millis(100);
/// Samples a zenoh subscriber queues before it holds the network back.
const ZENOH_QUEUE: usize = 8192;

/// The counters printed at exit.
#[derive(Default)]
struct Counters {
    events_out: AtomicU64,
    events_skipped: AtomicU64,
    frames_in: AtomicU64,
    frames_undelivered: AtomicU64,
    frames_out: AtomicU64,
    acks_out: AtomicU64,
    acks_in: AtomicU64,
    acks_refused: AtomicU64,
}

/// The final record: every counter, and the frames refused by reason.
#[derive(serde::Serialize)]
struct Record {
    role: &'static str,
    host: String,
    events_out: u64,
    events_skipped: u64,
    frames_in: u64,
    frames_undelivered: u64,
    frames_out: u64,
    acks_out: u64,
    acks_in: u64,
    acks_refused: u64,
    refused: BTreeMap<&'static str, u64>,
}

/// What every thread shares.
struct Shared {
    session: zenoh::Session,
    host: String,
    config: Config,
    counters: Counters,
    stop: AtomicBool,
    raw_events: bool,
    ros2: bool,
}

type Ready = crossbeam_channel::Sender<anyhow::Result<()>>;

/// One direction's thread body: reports readiness on `Ready`, returns its refusals.
type Direction = Box<dyn FnOnce(&Shared, Ready) -> anyhow::Result<Refused> + Send>;

/// A key chunk: non-empty, without `/` or zenoh's wildcard and verbatim characters.
fn key_chunk(what: &str, text: &str, wildcard_ok: bool) -> anyhow::Result<()> {
    let bad = text.is_empty()
        || text.contains(['/', '$', '#', '?'])
        || (text.contains('*') && !(wildcard_ok && (text == "*" || text == "**")));
    if bad {
        bail!("{what} {text:?} is not a zenoh key chunk (no '/', '*', '$', '#' or '?')");
    }
    Ok(())
}

fn hostname() -> anyhow::Result<String> {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into our buffer.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        bail!(
            "cannot read the host name: {}",
            std::io::Error::last_os_error()
        );
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    Ok(String::from_utf8_lossy(&buf[..end]).into_owned())
}

/// The zenoh configuration of `args`.
fn zenoh_config(args: &Args) -> anyhow::Result<zenoh::Config> {
    let file = match &args.zenoh_config {
        Some(path) => Some(
            zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("cannot read zenoh config {}: {e}", path.display()))?,
        ),
        None => None,
    };
    zenoh_session_config(
        file,
        &args.mode,
        args.multicast,
        &args.listen,
        &args.connect,
    )
}

/// `base` (or zenoh's defaults) with the bridge's options on top: `mode`, multicast scouting,
/// and the `listen` and `connect` endpoints when given (the bench's peers use it too).
pub(crate) fn zenoh_session_config(
    base: Option<zenoh::Config>,
    mode: &str,
    multicast: bool,
    listen: &[String],
    connect: &[String],
) -> anyhow::Result<zenoh::Config> {
    let mut config = base.unwrap_or_default();
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set("mode", format!("{mode:?}"))?;
    set("scouting/multicast/enabled", multicast.to_string())?;
    if !listen.is_empty() {
        set("listen/endpoints", json(listen))?;
    }
    if !connect.is_empty() {
        set("connect/endpoints", json(connect))?;
    }
    Ok(config)
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let host = match &args.host {
        Some(h) => h.clone(),
        None => hostname()?,
    };
    key_chunk("--host", &host, false)?;
    key_chunk("--from", &args.from, true)?;
    if args.ros2 {
        if args.role != Role::Daemon {
            bail!("--ros2 publishes events: it goes with --role daemon");
        }
        if !ros2::is_name_token(&host) {
            bail!(
                "--host {host:?} with --ros2: the host names the topic {}, so it must be a ROS 2 \
                 name token (letters, digits and '_', not starting with a digit)",
                ros2::keyword_events_topic("<host>")
            );
        }
    }
    let zconfig = zenoh_config(args)?;
    // The main thread's node catches SIGINT/SIGTERM for every thread.
    let node = ports::node(&format!("articulate-bridge-{}", std::process::id()))?;
    let session = zenoh::open(zconfig)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the zenoh session: {e}"))?;
    let shared = Arc::new(Shared {
        session,
        host,
        config,
        counters: Counters::default(),
        stop: AtomicBool::new(false),
        raw_events: args.raw_events,
        ros2: args.ros2,
    });
    let (ready_tx, ready_rx) = crossbeam_channel::unbounded();
    let mut threads = Vec::new();
    let from = args.from.clone();
    let wait = Duration::from_secs_f64(args.wait_s);
    let spawn = |name: &str, f: Direction| {
        let (shared, ready) = (Arc::clone(&shared), ready_tx.clone());
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let out = f(&shared, ready.clone());
                if let Err(e) = &out {
                    // Before it was ready: the main thread reports it. After: end the bridge.
                    let _ = ready.send(Err(anyhow::anyhow!("{e:#}")));
                    shared.stop.store(true, Ordering::Relaxed);
                }
                out
            })
            .context("cannot spawn a bridge thread")
    };
    match args.role {
        Role::Daemon => {
            threads.push(spawn("events-out", Box::new(events_out))?);
            threads.push(spawn(
                "frames-in",
                Box::new(move |s, r| frames_in(s, r, &from)),
            )?);
            threads.push(spawn("acks-out", Box::new(acks_out))?);
        }
        Role::Rig => {
            threads.push(spawn(
                "frames-out",
                Box::new(move |s, r| frames_out(s, r, wait)),
            )?);
            threads.push(spawn(
                "acks-in",
                Box::new(move |s, r| acks_in(s, r, &from)),
            )?);
        }
    }
    drop(ready_tx);
    let mut failure = None;
    for _ in 0..threads.len() {
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                failure = Some(e);
                break;
            }
            Err(_) => break,
        }
    }
    if failure.is_none() {
        tracing::info!(
            "bridge ready: role {:?}, host {}, zenoh id {}",
            args.role,
            shared.host,
            shared.session.zid()
        );
        while !shared.stop.load(Ordering::Relaxed) {
            if node.wait(POLL).is_err() {
                break; // SIGINT/SIGTERM
            }
        }
    }
    shared.stop.store(true, Ordering::Relaxed);
    let mut refused = Refused::new();
    for t in threads {
        match t.join() {
            Ok(Ok(r)) => {
                for (k, v) in r {
                    *refused.entry(k).or_default() += v;
                }
            }
            Ok(Err(e)) => {
                failure.get_or_insert(e);
            }
            Err(_) => {
                failure.get_or_insert(anyhow::anyhow!("a bridge thread panicked"));
            }
        }
    }
    // Still later errors on the channel (a thread that failed after it was ready).
    if let Some(e) = failure {
        return Err(e);
    }
    let c = &shared.counters;
    let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let record = Record {
        role: match args.role {
            Role::Daemon => "daemon",
            Role::Rig => "rig",
        },
        host: shared.host.clone(),
        events_out: get(&c.events_out),
        events_skipped: get(&c.events_skipped),
        frames_in: get(&c.frames_in),
        frames_undelivered: get(&c.frames_undelivered),
        frames_out: get(&c.frames_out),
        acks_out: get(&c.acks_out),
        acks_in: get(&c.acks_in),
        acks_refused: get(&c.acks_refused),
        refused: Refusal::ALL
            .iter()
            .map(|r| (r.name(), refused.get(r).copied().unwrap_or(0)))
            .collect(),
    };
    println!("{}", serde_json::to_string(&record)?);
    shared
        .session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot close the zenoh session: {e}"))?;
    Ok(ExitCode::SUCCESS)
}

/// Frames refused by a thread, by reason.
type Refused = BTreeMap<Refusal, u64>;

/// zenoh's error as an anyhow one, naming what was being done.
fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("zenoh: cannot {what}: {e}")
}

/// One zenoh publisher per stream under `prefix` (`articulate/<host>/<kind>`), made on first use.
struct Publishers<'a> {
    session: &'a zenoh::Session,
    prefix: String,
    by_stream: BTreeMap<u32, zenoh::pubsub::Publisher<'static>>,
}

impl<'a> Publishers<'a> {
    fn new(shared: &'a Shared, kind: &str) -> Self {
        Self {
            session: &shared.session,
            prefix: format!("articulate/{}/{kind}", shared.host),
            by_stream: BTreeMap::new(),
        }
    }

    /// A publisher on every key of this kind, to ask whether anyone subscribes.
    fn any(&self) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
        self.session
            .declare_publisher(format!("{}/*", self.prefix))
            .wait()
            .map_err(zerr("declare a publisher"))
    }

    /// Puts `bytes` on `<prefix>/<stream><suffix>`, in order, holding back rather than dropping.
    fn put(&mut self, stream: u32, suffix: &str, bytes: Vec<u8>) -> anyhow::Result<()> {
        let publisher = match self.by_stream.entry(stream) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => e.insert(
                self.session
                    .declare_publisher(format!("{}/{stream}", self.prefix))
                    .congestion_control(CongestionControl::Block)
                    .wait()
                    .map_err(zerr("declare a publisher"))?,
            ),
        };
        if suffix.is_empty() {
            publisher.put(bytes).wait().map_err(zerr("put"))
        } else {
            self.session
                .put(format!("{}/{stream}{suffix}", self.prefix), bytes)
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(zerr("put"))
        }
    }
}

fn matching(publisher: &zenoh::pubsub::Publisher<'_>) -> anyhow::Result<bool> {
    Ok(publisher
        .matching_status()
        .wait()
        .map_err(zerr("ask for matching subscribers"))?
        .matching())
}

/// Role daemon: the daemon's events to `articulate/<host>/events/<stream>` (and with `--ros2` as
/// CDR to the ROS 2 topic's key). Events are taken only while someone subscribes on zenoh
/// (until then they wait in the events buffer).
fn events_out(shared: &Shared, ready: Ready) -> anyhow::Result<Refused> {
    let node = ports::node(&format!("articulate-bridge-events-{}", std::process::id()))?;
    let sub = EventSubscriber::new(&node, &shared.config.ipc.events_service)?;
    let mut out = Publishers::new(shared, "events");
    let any = out.any()?;
    let ros2_out = match shared.ros2 {
        true => Some(
            shared
                .session
                .declare_publisher(
                    ros2::topic_key(&ros2::keyword_events_topic(&shared.host)).to_owned(),
                )
                .encoding(zenoh::bytes::Encoding::APPLICATION_CDR)
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(zerr("declare the ROS 2 publisher"))?,
        ),
        false => None,
    };
    let _ = ready.send(Ok(()));
    let c = &shared.counters;
    while !shared.stop.load(Ordering::Relaxed) {
        sub.wait(POLL)?;
        let ros2_matching = match &ros2_out {
            Some(p) => matching(p)?,
            None => false,
        };
        if !(ros2_matching || matching(&any)?) {
            continue;
        }
        let mut failure = Ok(());
        let (_, bad) = sub.drain(|e| {
            if failure.is_err() {
                return;
            }
            failure = out
                .put(e.stream_id(), "", e.to_json().into_bytes())
                .and_then(|()| {
                    if shared.raw_events {
                        out.put(e.stream_id(), "/raw", wire::bytes_of(e).to_vec())
                    } else {
                        Ok(())
                    }
                })
                .and_then(|()| match &ros2_out {
                    Some(p) => p
                        .put(ros2::keyword_event_cdr(e))
                        .wait()
                        .map_err(zerr("put")),
                    None => Ok(()),
                });
            c.events_out.fetch_add(1, Ordering::Relaxed);
        })?;
        c.events_skipped.fetch_add(bad as u64, Ordering::Relaxed);
        failure?;
    }
    Ok(Refused::new())
}

/// Role daemon: the daemon's acks to `articulate/<host>/acks/<stream>`.
fn acks_out(shared: &Shared, ready: Ready) -> anyhow::Result<Refused> {
    let node = ports::node(&format!("articulate-bridge-acks-{}", std::process::id()))?;
    let sub = ports::AckSubscriber::new(&node, &shared.config.ipc.frames_service)?;
    let mut out = Publishers::new(shared, "acks");
    let _ = ready.send(Ok(()));
    forward_bytes(shared, &sub, &mut out, &shared.counters.acks_out, |a| {
        a.stream_id()
    })
}

/// Puts the bytes of every sample `sub` receives on `out`, under its stream, until the stop
/// flag; counts them in `sent`.
fn forward_bytes<T: ports::Checked + wire::Plain>(
    shared: &Shared,
    sub: &ports::Subscription<T>,
    out: &mut Publishers<'_>,
    sent: &AtomicU64,
    stream_of: impl Fn(&T) -> u32,
) -> anyhow::Result<Refused> {
    while !shared.stop.load(Ordering::Relaxed) {
        let mut failure = Ok(());
        sub.wait_and_drain(POLL, |x| {
            if failure.is_ok() {
                failure = out.put(stream_of(x), "", wire::bytes_of(x).to_vec());
                sent.fetch_add(1, Ordering::Relaxed);
            }
        })?;
        failure?;
    }
    Ok(Refused::new())
}

/// A zenoh subscriber to `articulate/<from>/<kind>/*`, queueing [`ZENOH_QUEUE`] samples.
fn subscribe(
    shared: &Shared,
    from: &str,
    kind: &str,
) -> anyhow::Result<
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
> {
    shared
        .session
        .declare_subscriber(format!("articulate/{from}/{kind}/*"))
        .with(zenoh::handlers::FifoChannel::new(ZENOH_QUEUE))
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh: cannot declare the {kind} subscriber: {e}"))
}

/// Role daemon: frames of hosts `from` into the daemon's frames service, with its wake-up.
fn frames_in(shared: &Shared, ready: Ready, from: &str) -> anyhow::Result<Refused> {
    let node = ports::node(&format!("articulate-bridge-frames-{}", std::process::id()))?;
    let publisher = FramePublisher::new_bounded(&node, &shared.config.ipc.frames_service)?;
    let sub = subscribe(shared, from, "frames")?;
    let _ = ready.send(Ok(()));
    let mut gate = FrameGate::default();
    let c = &shared.counters;
    let mut warned = BTreeMap::new();
    while !shared.stop.load(Ordering::Relaxed) {
        let Some(sample) = sub.recv_timeout(POLL).map_err(zerr("receive frames"))? else {
            continue;
        };
        let key = sample.key_expr().as_str();
        match gate.admit(key, &sample.payload().to_bytes()) {
            Ok(frame) => {
                c.frames_in.fetch_add(1, Ordering::Relaxed);
                // Nobody took it (no daemon, or a full one for a second): a reliable capture
                // sends it again when the daemon asks.
                if publisher.send(&frame)? == 0 {
                    c.frames_undelivered.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(reason) => {
                if warned.insert(reason, ()).is_none() {
                    tracing::warn!(
                        "refused a frame on {key}: {} (counted; further ones silently)",
                        reason.name()
                    );
                }
            }
        }
    }
    Ok(gate.refused().clone())
}

/// Role rig: frames of the local captures to `articulate/<host>/frames/<stream>`, once a remote
/// bridge subscribes to them (so a capture waiting for a daemon starts when the path is whole).
fn frames_out(shared: &Shared, ready: Ready, wait: Duration) -> anyhow::Result<Refused> {
    let mut out = Publishers::new(shared, "frames");
    let any = out.any()?;
    let start = Instant::now();
    while !wait.is_zero() && !matching(&any)? {
        if start.elapsed() > wait {
            bail!(
                "no bridge subscribed to articulate/{}/frames within {} s",
                shared.host,
                wait.as_secs_f64()
            );
        }
        if shared.stop.load(Ordering::Relaxed) {
            return Ok(Refused::new());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let node = ports::node(&format!("articulate-bridge-frames-{}", std::process::id()))?;
    let sub = FrameSubscriber::new(&node, &shared.config.ipc.frames_service)?;
    let _ = ready.send(Ok(()));
    forward_bytes(shared, &sub, &mut out, &shared.counters.frames_out, |f| {
        f.stream_id()
    })
}

/// Role rig: the acks of hosts `from` into the local acks service.
fn acks_in(shared: &Shared, ready: Ready, from: &str) -> anyhow::Result<Refused> {
    let node = ports::node(&format!("articulate-bridge-acks-{}", std::process::id()))?;
    let acks = Sender::acks(
        &node,
        &ports::acks_service_name(&shared.config.ipc.frames_service),
    )?;
    let sub = subscribe(shared, from, "acks")?;
    let _ = ready.send(Ok(()));
    let c = &shared.counters;
    while !shared.stop.load(Ordering::Relaxed) {
        let Some(sample) = sub.recv_timeout(POLL).map_err(zerr("receive acks"))? else {
            continue;
        };
        let stream = wire::key_stream(sample.key_expr().as_str());
        match stream.and_then(|s| wire::decode_ack(&sample.payload().to_bytes(), s)) {
            Some(ack) => {
                acks.send(ack)?;
                c.acks_in.fetch_add(1, Ordering::Relaxed);
            }
            None => {
                c.acks_refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    Ok(Refused::new())
}
