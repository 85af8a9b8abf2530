//! `articulate bridge` over zenoh on loopback only (peer mode, explicit `tcp/127.0.0.1`
//! endpoints, multicast scouting off): a replay on host "rig" -> rig bridge -> daemon bridge ->
//! daemon -> daemon bridge -> a zenoh subscriber of the test's own. Every frame and every event
//! arrives, in order per stream; a bridge SIGKILLed and restarted resumes with the daemon
//! running; bad input from zenoh is refused and counted.
//!
//! Synchronisation is on readiness lines, acks and counts; the watchdog only guards failures.

use std::time::Instant;

use articulate::ipc::wire;
use articulate::ipc::{Frame, UnitMotionEvent};
use articulate::online::EventRecord;
use articulate::synth::{SynthSpec, Synthetic};
use zenoh::Wait;

use crate::common::{Env, Proc, WATCHDOG, received_once, replay_undelivered, write_csv};

const DEMO_CONFIG: &str = include_str!("../../examples/data/demo.toml");

/// A TCP port free on loopback now (the kernel's pick; the bridge binds it right after).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The test's own zenoh peer: listens on `port`, nothing else, no multicast.
fn session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"{}\"]", endpoint(port)))
        .unwrap();
    zenoh::open(c).wait().unwrap()
}

/// `articulate bridge` with `args`, once it says it is ready.
fn bridge(env: &Env, args: &[&str]) -> Proc {
    let mut all = vec!["bridge", "--config", env.config.to_str().unwrap()];
    all.extend_from_slice(args);
    let mut p = Proc::spawn(&all, true);
    p.wait_stderr("bridge ready");
    p
}

/// A test's two host names: each test has its own, so a zenoh peer of one test that reached
/// another's (a port reused between them, gossip) puts and takes none of its keys.
#[derive(Clone, Copy)]
struct Hosts {
    lab: &'static str,
    rig: &'static str,
}

/// The daemon's host: events out (and raw), frames in, acks out; listens on `listen`,
/// connects to the test's subscriber on `subscriber`.
fn daemon_bridge(env: &Env, hosts: Hosts, listen: u16, subscriber: u16) -> Proc {
    let (l, c) = (endpoint(listen), endpoint(subscriber));
    let args = ["--role", "daemon", "--host", hosts.lab, "--from", hosts.rig];
    let mut all = args.to_vec();
    all.extend(["--listen", &l, "--connect", &c, "--raw-events"]);
    bridge(env, &all)
}

/// The capture host: its frames out, the daemon's acks in, connecting to the daemon bridge.
/// It listens on a loopback port of its own: zenoh's default for a peer is every interface.
fn rig_bridge(env: &Env, hosts: Hosts, daemon_port: u16) -> Proc {
    let (c, l) = (endpoint(daemon_port), endpoint(free_port()));
    bridge(
        env,
        &[
            "--role",
            "rig",
            "--host",
            hosts.rig,
            "--from",
            hosts.lab,
            "--listen",
            &l,
            "--connect",
            &c,
        ],
    )
}

/// The final counters a bridge prints at SIGTERM.
fn bridge_record(p: &mut Proc) -> serde_json::Value {
    p.terminate();
    let lines = p.stdout_lines();
    serde_json::from_str(lines.last().expect("a counters line")).unwrap()
}

/// Events off zenoh: the JSON record and the raw payload of each, by arrival.
struct Received {
    json: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    raw: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    events: Vec<(String, EventRecord)>,
    raws: Vec<UnitMotionEvent>,
}

impl Received {
    fn new(s: &zenoh::Session, hosts: Hosts) -> Self {
        let sub = |k: &str| {
            s.declare_subscriber(k)
                .with(zenoh::handlers::FifoChannel::new(65536))
                .wait()
                .unwrap()
        };
        Self {
            json: sub(&format!("articulate/{}/events/*", hosts.lab)),
            raw: sub(&format!("articulate/{}/events/*/raw", hosts.lab)),
            events: Vec::new(),
            raws: Vec::new(),
        }
    }

    /// Blocks until `n` events (JSON and raw) have arrived.
    fn wait_for(&mut self, n: usize) {
        let deadline = Instant::now() + WATCHDOG;
        while self.events.len() < n || self.raws.len() < n {
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(
                !left.is_zero(),
                "{} of {n} events arrived",
                self.events.len()
            );
            if self.events.len() < n {
                if let Some(s) = self.json.recv_timeout(left).unwrap() {
                    let r = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
                    self.events.push((s.key_expr().to_string(), r));
                }
            } else if let Some(s) = self.raw.recv_timeout(left).unwrap() {
                self.raws
                    .push(wire::from_bytes(&s.payload().to_bytes()).unwrap());
            }
        }
    }
}

/// The chain of the issue, twice over: stream 0 through every hop, its rig bridge SIGKILLed
/// once events flow and restarted while the replay waits; then the daemon bridge SIGKILLed
/// and restarted, and stream 1 through the restarted chain. The daemon runs throughout.
#[test]
fn frames_and_events_cross_two_bridges_and_a_killed_bridge_resumes() {
    let daemon_env = Env::new("bridge-daemon", "", DEMO_CONFIG);
    // The rig's own iceoryx2 services: its captures and its bridge only.
    let rig_env = Env::new("bridge-rig", "", "");
    let synth = Synthetic::generate(&SynthSpec::default());
    let csv = write_csv(&rig_env, "rec.csv", &synth);
    let n_frames = synth.recording.n_frames() as u64;

    let hosts = Hosts {
        lab: "lab",
        rig: "rig",
    };
    let (sub_port, daemon_port) = (free_port(), free_port());
    let zsession = session(sub_port);
    let mut received = Received::new(&zsession, hosts);
    let jsonl = events_jsonl(&daemon_env);
    let mut daemon = Proc::daemon(&daemon_env);
    let mut lab = daemon_bridge(&daemon_env, hosts, daemon_port, sub_port);
    let mut rig = rig_bridge(&rig_env, hosts, daemon_port);

    let mut replay = Proc::replay(&rig_env, &csv, &["--speed", "10", "--wait-s", "60"]);
    received.wait_for(1);
    rig.signal(libc::SIGKILL);
    assert!(!rig.wait_exit().success());
    let mut rig = rig_bridge(&rig_env, hosts, daemon_port);
    assert!(
        replay.wait_exit().success(),
        "{}",
        replay.stderr_seen.join("\n")
    );
    let replayed = replay.stdout_lines().join("\n");
    assert!(
        replayed.contains(&format!("acknowledged {n_frames} frames"))
            && replayed.contains("lost 0"),
        "{replayed}"
    );

    // Every event of the processed frames is in the daemon's sink (written before the ack that
    // ended the replay was sent): the daemon bridge may die once they are across.
    received.wait_for(read_events(&jsonl).len());
    // The daemon bridge dies and comes back; stream 1 crosses the restarted chain.
    lab.signal(libc::SIGKILL);
    assert!(!lab.wait_exit().success());
    let mut lab = daemon_bridge(&daemon_env, hosts, daemon_port, sub_port);
    let mut replay = Proc::replay(&rig_env, &csv, &["--speed", "0", "--stream", "1"]);
    assert!(
        replay.wait_exit().success(),
        "{}",
        replay.stderr_seen.join("\n")
    );

    daemon.terminate();
    let stats = daemon_env.final_stats();
    let local = read_events(&jsonl);
    assert_eq!(local.len() as u64, stats.events_published);
    received.wait_for(local.len());

    // Every frame was accepted and processed once, per stream. Stream 0 lost frames in flight
    // with its rig bridge: the daemon rejected the frames after them as a gap and asked for
    // them again (received more than once); stream 1 crossed exactly once.
    for s in &stats.streams {
        assert_eq!(
            (s.accepted, s.processed, s.lost, s.dropped),
            (n_frames, n_frames, 0, 0),
            "stream {}",
            s.stream
        );
    }
    let s1 = stats.streams.iter().find(|s| s.stream == 1).unwrap();
    assert_eq!((received_once(s1), s1.resumes), (n_frames, 0), "{s1:?}");
    // Every event the daemon published arrived over zenoh, on its stream's key, in order,
    // as JSON and as the payload's bytes.
    let over_zenoh: Vec<EventRecord> = received.events.iter().map(|(_, r)| r.clone()).collect();
    assert_eq!(over_zenoh, local);
    for (key, r) in &received.events {
        assert_eq!(
            key,
            &format!("articulate/{}/events/{}", hosts.lab, r.stream)
        );
    }
    let raw: Vec<EventRecord> = received.raws.iter().map(EventRecord::from).collect();
    assert_eq!(raw, local);
    for stream in [0, 1] {
        let numbers: Vec<u64> = local
            .iter()
            .filter(|e| e.stream == stream)
            .map(|e| e.event.unwrap())
            .collect();
        assert!(!numbers.is_empty(), "stream {stream} had no events");
        assert!(numbers.iter().enumerate().all(|(i, &n)| n == i as u64));
    }

    let lab_counts = bridge_record(&mut lab);
    let rig_counts = bridge_record(&mut rig);
    assert_eq!(lab_counts["frames_undelivered"], 0, "{lab_counts}");
    assert!(rig_counts["acks_in"].as_u64().unwrap() > 0, "{rig_counts}");
}

/// With one reliable stream and nothing killed, the daemon gets every frame once: the zenoh
/// leg loses none, and no resume is asked but for frames an iceoryx2 leg counted as held back
/// (a bridge that lost or reordered a frame would cause one). Bad frames put on zenoh are
/// refused and counted by the daemon's bridge, which goes on.
#[test]
fn the_bridge_keeps_order_and_refuses_bad_frames() {
    let daemon_env = Env::new("bridge-order", "", DEMO_CONFIG);
    let rig_env = Env::new("bridge-order-rig", "", "");
    let synth = Synthetic::generate(&SynthSpec::default());
    let csv = write_csv(&rig_env, "rec.csv", &synth);
    let n_frames = synth.recording.n_frames() as u64;
    let hosts = Hosts {
        lab: "order-lab",
        rig: "order-rig",
    };
    let (sub_port, daemon_port) = (free_port(), free_port());
    let zsession = session(sub_port);
    let acks = zsession
        .declare_subscriber(format!("articulate/{}/acks/7", hosts.lab))
        .with(zenoh::handlers::FifoChannel::new(1024))
        .wait()
        .unwrap();
    let mut daemon = Proc::daemon(&daemon_env);
    let mut lab = daemon_bridge(&daemon_env, hosts, daemon_port, sub_port);
    let mut rig = rig_bridge(&rig_env, hosts, daemon_port);
    let mut replay = Proc::replay(&rig_env, &csv, &["--speed", "0"]);
    assert!(
        replay.wait_exit().success(),
        "{}",
        replay.stderr_seen.join("\n")
    );
    let replay_lines = replay.stdout_lines();
    let undelivered_at_rig = replay_undelivered(&replay_lines);
    let replay_said = replay_lines.join("\n");

    // Bad input on stream 7 of the rig host (the daemon bridge takes its frames only), then
    // one good frame: its ack says the bridge has handled everything before it.
    let key = format!("articulate/{}/frames/7", hosts.rig);
    let good = Frame::new(7, 0, 1, &[1.0, 2.0]).unwrap();
    let mut bad_schema = wire::bytes_of(&good).to_vec();
    bad_schema[0] = 1;
    let bad: Vec<Vec<u8>> = vec![
        b"{\"sequence\": 1, \"values\": [1.0".to_vec(),
        b"\x02\x00".to_vec(),
        // JSON has no NaN; an f32 overflow does not parse.
        bad_schema,
        wire::bytes_of(&Frame::new(7, 1, 2, &[f32::NAN, 2.0]).unwrap()).to_vec(),
        wire::bytes_of(&Frame::new(8, 1, 2, &[1.0, 2.0]).unwrap()).to_vec(),
        br#"{"sequence":1,"capture_ns":2,"values":[1e40,2.0]}"#.to_vec(),
    ];
    let publisher = zsession.declare_publisher(&key).wait().unwrap();
    // Matching: the daemon bridge's subscriber is known here before anything is put.
    let deadline = Instant::now() + WATCHDOG;
    while !publisher.matching_status().wait().unwrap().matching() {
        assert!(
            Instant::now() < deadline,
            "the daemon bridge never subscribed"
        );
        std::thread::yield_now();
    }
    publisher
        .put(wire::bytes_of(&good).to_vec())
        .wait()
        .unwrap();
    for b in &bad {
        publisher.put(b.clone()).wait().unwrap();
    }
    let wider = Frame::new(7, 2, 3, &[1.0, 2.0, 3.0]).unwrap();
    publisher
        .put(wire::bytes_of(&wider).to_vec())
        .wait()
        .unwrap();
    let last = br#"{"sequence":3,"capture_ns":4,"values":[3.0,4.0]}"#;
    publisher.put(last.to_vec()).wait().unwrap();
    loop {
        let s = acks
            .recv_timeout(WATCHDOG)
            .unwrap()
            .expect("an ack of stream 7");
        let ack = wire::decode_ack(&s.payload().to_bytes(), 7).expect("a well-formed ack");
        if ack.processed() == Some(3) {
            break;
        }
    }
    let counts = bridge_record(&mut lab);
    let refused = &counts["refused"];
    assert_eq!(
        (
            &refused["malformed"],
            &refused["schema"],
            &refused["nonfinite"],
            &refused["stream"],
            &refused["width"],
        ),
        (&3.into(), &1.into(), &1.into(), &1.into(), &1.into()),
        "{counts}"
    );
    let rig_counts = bridge_record(&mut rig);
    // The zenoh leg loses nothing: every frame the rig bridge put reached the daemon bridge
    // (beside them, the two good frames of stream 7 put here).
    assert_eq!(
        counts["frames_in"].as_u64(),
        rig_counts["frames_out"].as_u64().map(|n| n + 2),
        "{counts} {rig_counts}"
    );
    daemon.terminate();
    let stats = daemon_env.final_stats();
    let s = stats.streams.iter().find(|s| s.stream == 0).unwrap();
    assert_eq!(
        (received_once(s), s.accepted, s.processed, s.lost),
        (n_frames, n_frames, n_frames, 0),
        "{s:?}"
    );
    // A resume asks again for a frame that did not arrive in order. The iceoryx2 legs may
    // hold a frame back past the bounded publishers' limit on a loaded machine (the replay
    // into the rig bridge, the daemon bridge into the daemon); both count it. A bridge that
    // lost or reordered a frame would cause a resume neither explains.
    let held_back = undelivered_at_rig + counts["frames_undelivered"].as_u64().unwrap();
    assert!(
        s.resumes <= held_back,
        "{} resumes, {held_back} frames held back: {replay_said} {counts} {rig_counts}",
        s.resumes
    );
    // Nothing refused, but, after a frame held back, the frames behind it (gaps) and those
    // sent again that had arrived (duplicates).
    let after_held_back =
        |reason: &str| held_back > 0 && (reason == "gap" || reason == "duplicate");
    assert!(
        s.rejected
            .iter()
            .all(|(reason, &n)| n == 0 || after_held_back(reason)),
        "{:?}",
        s.rejected
    );
    // The good frames of stream 7 reached the daemon, nothing else of it.
    let s7 = stats.streams.iter().find(|s| s.stream == 7).unwrap();
    assert_eq!((s7.received, s7.accepted), (2, 2));
}

/// Bad command lines and configurations are one-line errors (exit 2).
#[test]
fn bad_bridge_options_are_one_line_errors() {
    use crate::common::{articulate_guarded, assert_one_line_error};
    let cases: [(&[&str], &str); 6] = [
        (&["bridge", "--host", "a/b"], "not a zenoh key chunk"),
        (
            &["bridge", "--host", "my-lab", "--ros2"],
            "ROS 2 name token",
        ),
        (
            &["bridge", "--role", "rig", "--ros2"],
            "goes with --role daemon",
        ),
        (&["bridge", "--from", "r*g"], "not a zenoh key chunk"),
        (&["bridge", "--listen", "nonsense"], "zenoh"),
        (&["bridge", "--mode", "router"], "invalid value"),
    ];
    for (args, says) in cases {
        assert_one_line_error(&articulate_guarded(args), says, &args.join(" "));
    }
}

/// Sets `[daemon] events_jsonl` in `env`'s config: every event the daemon publishes, written
/// right after it is sent. Returns the file.
fn events_jsonl(env: &Env) -> std::path::PathBuf {
    let path = env.path("events.jsonl");
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(&env.config).unwrap()).unwrap();
    let daemon = table.get_mut("daemon").unwrap().as_table_mut().unwrap();
    daemon.insert("events_jsonl".into(), path.display().to_string().into());
    std::fs::write(&env.config, toml::to_string(&table).unwrap()).unwrap();
    path
}

fn read_events(path: &std::path::Path) -> Vec<EventRecord> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}
