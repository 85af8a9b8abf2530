"""Python capture -> the real Rust daemon -> Python subscribers, against the Rust path.

Real processes over real iceoryx2: `articulate daemon`, `articulate replay` and `listen`, the
examples replay_csv.py and controller.py, and this process's own ports.
"""

import json
import re

import articulate_client as ac
from articulate_client import payload as pl
from articulate_client import qos

from conftest import BUNDLED_CSV, Env, Proc, articulate_bin, python_example

# What must agree between the two paths: all but the capture and publish times.
SAME = ("stream", "event", "keyword", "letters", "start_frame", "end_frame", "decided_frame")


def collect_until_exit(proc: Proc, sub: ac.EventSubscriber, events: list) -> int:
    """Receives events while `proc` runs (bounded listener waits), then its exit code."""
    while proc.child.poll() is None:
        event = sub.wait(0.05)
        if event is not None:
            events.append(event)
    code = proc.wait_exit()
    events.extend(sub.drain())
    return code


def rust_path(tmp_path, procs) -> tuple:
    """`articulate daemon` + `replay --speed 0` + `listen --json` on the bundled recording."""
    env = Env(tmp_path / "rust", "rust-path", demo=True)
    daemon = Proc.daemon(env)
    listener = Proc.listen(env)
    replay = Proc([articulate_bin(), "replay", BUNDLED_CSV, "--config", env.config,
                   "--speed", "0"], True)
    procs += [daemon, listener, replay]
    assert replay.wait_exit() == 0, "\n".join(replay.stderr_seen)
    daemon.terminate()
    listener.terminate()
    return [json.loads(l) for l in listener.stdout_lines()], env.final_stats()


def test_python_capture_and_subscribers_get_the_rust_paths_events(tmp_path, procs):
    rust_events, rust_stats = rust_path(tmp_path, procs)
    env = Env(tmp_path / "py", "py-path", demo=True)
    # This process creates every service before the daemon exists (events, frames, acks and
    # their wake-up services), so the daemon must open what Python created.
    sub = ac.EventSubscriber(env.events)
    creator = ac.FramePublisher(99, env.frames)
    before_ns = ac.monotonic_ns()
    daemon = Proc.daemon(env)
    controller = python_example("controller.py", "--service", env.events, "--on", "0=first")
    procs += [daemon, controller]
    # The controller subscribes before the first frame is sent: an event published before a
    # subscriber exists never reaches it.
    controller.wait_stderr("listening on")
    replay = python_example("replay_csv.py", BUNDLED_CSV, "--service", env.frames,
                            "--speed", "0")
    procs.append(replay)
    events = []
    assert collect_until_exit(replay, sub, events) == 0, "\n".join(replay.stderr_seen)
    assert replay.stdout_lines()[0].startswith("sent 4800 frames")
    daemon.child.send_signal(15)
    assert collect_until_exit(daemon, sub, events) == 0, "\n".join(daemon.stderr_seen)
    after_ns = ac.monotonic_ns()
    stats = env.final_stats()

    # Every frame arrived and was processed; every event published reached the subscriber.
    assert len(stats["streams"]) == 1, "stream 99 never sent a frame"
    s = stats["streams"][0]
    assert (s["received"], s["accepted"], s["processed"], s["dropped"]) == (4800,) * 3 + (0,)
    assert sum(s["rejected"].values()) == 0
    assert sub.malformed == 0
    assert len(events) == stats["events_published"] == s["events"]
    assert rust_stats["events_published"] == len(rust_events)
    assert len(events) >= 30, "the bundled recording's 39 planted units"
    # The same events as the Rust path: ids, letters, spans, numbers, deciding frames.
    py = [e.to_record() for e in events]
    assert [{k: e[k] for k in SAME} for e in py] == [{k: e[k] for k in SAME} for e in rust_events]
    # Capture stamps t0 + t / 60 Hz as `replay` does; the daemon stamps on the same clock.
    assert [e["end_ns"] - e["start_ns"] for e in py] == \
        [e["end_ns"] - e["start_ns"] for e in rust_events]
    assert all(before_ns <= e.publish_ns <= after_ns for e in events)
    assert all(len(e.letters) == e.n_letters and e.schema_version == pl.EVENT_SCHEMA_VERSION
               for e in events)

    # The controller example printed every event, and acted on keyword 0's.
    lines = [controller.stdout.get(timeout=120) for _ in range(len(events))]
    controller.terminate()
    assert [int(re.search(r"event (\d+)", l).group(1)) for l in lines if "->" not in l] == \
        list(range(len(events)))[:len([l for l in lines if "->" not in l])]
    printed = lines + controller.stdout_lines()
    assert sum("->" not in l for l in printed) == len(events)
    assert sum("-> first" in l for l in printed) == sum(e.keyword_id == 0 for e in events) > 0
    creator.close()
    sub.close()


def type_detail(static_config) -> tuple:
    """(type name, size, alignment) of a service's payload as the service recorded it."""
    d = str(static_config.message_type_details.payload)
    name = re.search(r'data: "([^"]*)"', d).group(1)
    size = int(re.search(r"size: (\d+)", d).group(1))
    align = int(re.search(r"alignment: (\d+)", d).group(1))
    return name, size, align


def test_services_the_daemon_created_have_the_clients_qos_and_types(tmp_path, procs):
    env = Env(tmp_path, "daemon-created")
    daemon = Proc.daemon(env)
    procs.append(daemon)
    pub = ac.FramePublisher(0, env.frames)
    sub = ac.EventSubscriber(env.events)
    for service, mine, payload in ((pub.service, qos.FRAMES_QOS, pl.Frame),
                                   (sub.service, qos.EVENTS_QOS, pl.UnitMotionEvent)):
        sc = service.static_config
        got = qos.PubSubQos(sc.has_safe_overflow, sc.subscriber_max_buffer_size,
                            sc.history_size, sc.max_publishers, sc.max_subscribers)
        assert got == mine
        assert type_detail(sc) == (payload.type_name(), 544 if payload is pl.Frame else 224, 8)
    daemon.terminate()


def test_bad_frames_from_python_are_rejected_and_counted_as_from_rust(tmp_path, procs):
    # tests/integration/ingest.rs sends the same frames from Rust and asserts the same counts.
    env = Env(tmp_path, "bad-frames", "workers = 1")
    daemon = Proc.daemon(env)
    procs.append(daemon)
    pub = ac.FramePublisher(0, env.frames)
    assert pub.n_daemons() >= 1, "the daemon is ready"

    def send(values, seq):
        pub.sequence = seq
        pub.send_frame_delivered(pub.frame(values, capture_ns=1_000 * seq), timeout=60)

    good = [0.5] * 8
    seq = 0
    for _ in range(10):
        send(good, seq)
        seq += 1
    send(good[:3] + [float("nan")] + good[4:], seq)  # rejected: NaN
    seq += 1
    send([float("-inf")] + good[1:], seq)  # rejected: inf
    seq += 1
    send([0.5] * 9, seq)  # rejected: 9 values, the stream has 8
    seq += 1
    send(good, seq - 5)  # rejected: backwards (the last accepted is 9)
    send(good, 9)  # rejected: repeats the last accepted sequence number
    for _ in range(10):
        send(good, seq)
        seq += 1
    # Too many values: refused here as by Rust's Frame::new; written anyway (as a foreign
    # peer could), and with a foreign schema version, the daemon counts them malformed.
    try:
        pub.frame([0.5] * (pl.MAX_VALUES + 1))
        raise AssertionError("129 values accepted")
    except ValueError:
        pass
    raw = pub.frame(good, capture_ns=1_000 * seq)
    raw.n_values = pl.MAX_VALUES + 1
    pub.send_frame_delivered(raw)
    foreign = pub.frame(good, capture_ns=1_000 * seq)
    foreign.schema_version = 1
    pub.send_frame_delivered(foreign)
    # The daemon processed the last good frame, and still runs.
    assert pub.wait_processed(seq - 1, 60)
    assert pub.processed == seq - 1
    daemon.terminate()
    s = env.final_stats()["streams"][0]
    # As from Rust (tests/integration/ingest.rs), plus the two malformed frames.
    assert (s["received"], s["accepted"], s["processed"]) == (25 + 2, 20, 20)
    assert s["rejected"]["non_finite"] == 2
    assert s["rejected"]["width"] == 1
    assert s["rejected"]["backwards"] == 2
    assert s["rejected"]["malformed"] == 2
    assert sum(s["rejected"].values()) == 7
    # One warning per reason per interval, not one per frame.
    assert daemon.stderr_count("frame rejected") == 3 + 1
    assert daemon.stderr_count('reason="backwards"') == 1
    pub.close()
