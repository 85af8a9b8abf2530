"""Frame publishers and event subscribers on the daemon's iceoryx2 services."""

import ctypes
import itertools
import os
import time
from dataclasses import dataclass
from typing import Iterator, List, Optional, Sequence, Tuple, Union

import iceoryx2 as iox2
import numpy as np

from . import payload as pl
from .qos import (
    ACKS_QOS,
    EVENTS_QOS,
    EVENTS_SERVICE,
    FRAMES_QOS,
    FRAMES_SERVICE,
    WAKE_QOS,
    PubSubQos,
    acks_service_name,
)

_NODE_IDS = itertools.count()

# A listener wait below the socket's 1 us resolution becomes a zero receive timeout, which
# POSIX reads as "block forever": such a wait is a plain drain instead.
_MIN_WAIT_S = 1e-6


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC in nanoseconds: the clock the daemon and `articulate replay` stamp with."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def make_node(name: Optional[str] = None) -> "iox2.Node":
    """An iceoryx2 node with iceoryx2's own logging reduced to errors.

    Signal handling stays Python's (SIGINT raises KeyboardInterrupt).
    """
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    if name is None:
        name = f"articulate-py-{os.getpid()}-{next(_NODE_IDS)}"
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def pubsub_service(node: "iox2.Node", name: str, payload: type, qos: PubSubQos):
    """Opens publish-subscribe service `name`, or creates it with exactly the daemon's `qos`."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .enable_safe_overflow(qos.safe_overflow)
        .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
        .history_size(qos.history_size)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .open_or_create()
    )


def wake_service(node: "iox2.Node", name: str):
    """Opens the wake-up event service `name`, or creates it as the daemon does."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(WAKE_QOS.max_notifiers)
        .max_listeners(WAKE_QOS.max_listeners)
        .open_or_create()
    )


class _Ports:
    """Ports released by `close()` or at the end of a `with` block."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _delete_ports(owner, *names: str) -> None:
    """Deletes the iceoryx2 ports `owner` holds as attributes `names` (each once)."""
    for name in names:
        port = getattr(owner, name, None)
        if port is not None:
            port.delete()
            setattr(owner, name, None)


class NotDelivered(RuntimeError):
    """No daemon took a frame within the time given."""


Values = Union[np.ndarray, Sequence[float]]


class FramePublisher(_Ports):
    """Publishes the frames of one capture stream to the daemon.

    Frames carry flags 0: the daemon's non-reliable rules. Any first sequence number is
    accepted, gaps are allowed, a sequence number not above the last accepted one is rejected
    (`backwards`), and nothing is acknowledged or re-sent. A frame no daemon took (none running,
    or one not yet connected) is lost; `send_delivered` retries until one takes it. The daemon
    validates what arrives: NaN or infinite values, and a value count other than the stream's
    first frame's, are rejected and counted, never fatal.

    The daemon acknowledges what its worker processed (`PROGRESS` acks on
    `<service>/acks`): `wait_processed` waits for a frame to be processed, so a capture that
    ends knows when the daemon has everything.
    """

    def __init__(
        self,
        stream_id: int,
        service: str = FRAMES_SERVICE,
        *,
        first_sequence: int = 0,
        node: Optional["iox2.Node"] = None,
    ):
        self.stream_id = stream_id
        self.service_name = service
        #: The sequence number of the next frame `send` publishes.
        self.sequence = first_sequence
        self._node = node if node is not None else make_node()
        self._service = pubsub_service(self._node, service, pl.Frame, FRAMES_QOS)
        self._wake = wake_service(self._node, service)
        self._publisher = (
            self._service.publisher_builder()
            .backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered)
            .create()
        )
        self._notifier = self._wake.notifier_builder().create()
        acks = acks_service_name(service)
        self._acks = (
            pubsub_service(self._node, acks, pl.FrameAck, ACKS_QOS)
            .subscriber_builder()
            .buffer_size(ACKS_QOS.subscriber_max_buffer_size)
            .create()
        )
        self._acks_listener = wake_service(self._node, acks).listener_builder().create()
        self._acks.receive()  # connect now
        #: The last sequence number the daemon's worker processed (None: none yet).
        self.processed: Optional[int] = None

    @property
    def service(self):
        """The frames service (iceoryx2 port factory: static and dynamic config)."""
        return self._service

    def n_daemons(self) -> int:
        """Daemons ready to take frames: subscribers that also listen for wake-ups."""
        subscribers = self._service.dynamic_config.number_of_subscribers
        return min(subscribers, self._wake.dynamic_config.number_of_listeners)

    def wait_for_daemon(self, timeout: float) -> bool:
        """Waits up to `timeout` seconds for a daemon to subscribe; whether one did."""
        deadline = time.monotonic() + timeout
        while self.n_daemons() == 0:
            if time.monotonic() >= deadline:
                return False
            self._node.wait(iox2.Duration.from_millis(5))
        return True

    def frame(self, values: Values, capture_ns: Optional[int] = None) -> pl.Frame:
        """The next frame of values (its sequence number is `self.sequence`, not advanced).

        Raises ValueError for no values or more than `MAX_VALUES`, as the Rust `Frame::new`.
        """
        v = np.ascontiguousarray(values, dtype=np.float32).reshape(-1)
        if v.size == 0 or v.size > pl.MAX_VALUES:
            raise ValueError(f"a frame holds 1 to {pl.MAX_VALUES} values, got {v.size}")
        f = pl.Frame()
        f.schema_version = pl.SCHEMA_VERSION
        f.stream_id = self.stream_id
        f.sequence = self.sequence
        f.capture_ns = monotonic_ns() if capture_ns is None else capture_ns
        f.n_values = v.size
        f.flags = 0
        ctypes.memmove(f.values, v.ctypes.data, v.nbytes)
        return f

    def send_frame(self, frame: pl.Frame) -> int:
        """Publishes `frame` as it is and wakes the daemon; how many daemons took it."""
        sample = self._publisher.loan_uninit()
        n = sample.write_payload(frame).send()
        self._notifier.notify()
        return n

    def send(self, values: Values, capture_ns: Optional[int] = None) -> int:
        """Publishes the next frame (stamped now on CLOCK_MONOTONIC unless `capture_ns` is
        given) and advances the sequence number; how many daemons took it (0: lost)."""
        n = self.send_frame(self.frame(values, capture_ns))
        self.sequence += 1
        return n

    def send_delivered(
        self, values: Values, capture_ns: Optional[int] = None, timeout: float = 30.0
    ) -> None:
        """`send`, offering the same frame again until a daemon takes it; raises NotDelivered
        after `timeout` seconds."""
        self.send_frame_delivered(self.frame(values, capture_ns), timeout)
        self.sequence += 1

    def send_frame_delivered(self, frame: pl.Frame, timeout: float = 30.0) -> None:
        """`send_frame` until a daemon takes `frame`; raises NotDelivered after `timeout` s."""
        deadline = time.monotonic() + timeout
        while self.send_frame(frame) == 0:
            if time.monotonic() >= deadline:
                raise NotDelivered(f"no daemon took frame {frame.sequence} within {timeout} s")
            self._node.wait(iox2.Duration.from_micros(500))

    def _read_acks(self) -> None:
        self._acks_listener.try_wait()
        while True:
            sample = self._acks.receive()
            if sample is None:
                return
            a = sample.payload().contents
            good = (
                a.schema_version == pl.ACK_SCHEMA_VERSION
                and a.stream_id == self.stream_id
                and a.kind == pl.ACK_PROGRESS
                and a.processed != pl.ACK_NONE
            )
            processed = a.processed
            sample.delete()
            if good:
                self.processed = processed

    def wait_processed(self, sequence: int, timeout: float) -> bool:
        """Waits up to `timeout` seconds for the daemon to acknowledge that it processed the
        stream's frames up to `sequence`; whether it did."""
        deadline = time.monotonic() + timeout
        while True:
            self._read_acks()
            if self.processed is not None and self.processed >= sequence:
                return True
            left = deadline - time.monotonic()
            if left < _MIN_WAIT_S:
                return False
            self._acks_listener.timed_wait(iox2.Duration.from_secs_f64(min(left, 1.0)))

    def close(self) -> None:
        """Releases the ports (frames sent but not yet taken by a daemon are then lost)."""
        _delete_ports(self, "_acks_listener", "_acks", "_notifier", "_publisher")


@dataclass(frozen=True)
class Event:
    """One unit-motion event: every field of the `UnitMotionEvent` payload."""

    schema_version: int
    stream_id: int
    event_sequence: int
    keyword_id: int
    n_letters: int
    start_frame: int
    end_frame: int
    start_ns: int
    end_ns: int
    publish_ns: int
    decided_frame: int
    kind: int
    count: int
    period_ns: int
    period_spread_ns: int
    letters: Tuple[int, ...]

    @classmethod
    def from_payload(cls, p: pl.UnitMotionEvent) -> "Event":
        """Copies a received payload (the sample's memory is not kept)."""
        n = min(p.n_letters, pl.MAX_LETTERS)
        return cls(
            schema_version=p.schema_version,
            stream_id=p.stream_id,
            event_sequence=p.event_sequence,
            keyword_id=p.keyword_id,
            n_letters=p.n_letters,
            start_frame=p.start_frame,
            end_frame=p.end_frame,
            start_ns=p.start_ns,
            end_ns=p.end_ns,
            publish_ns=p.publish_ns,
            decided_frame=p.decided_frame,
            kind=p.kind,
            count=p.count,
            period_ns=p.period_ns,
            period_spread_ns=p.period_spread_ns,
            letters=tuple(p.letters[:n]),
        )

    def is_well_formed(self) -> bool:
        """The schema version and the kind are known and the letter count within
        1..=MAX_LETTERS (the Rust subscriber's check)."""
        return (
            self.schema_version == pl.EVENT_SCHEMA_VERSION
            and self.kind < len(pl.EVENT_KINDS)
            and 1 <= self.n_letters <= pl.MAX_LETTERS
        )

    @property
    def kind_name(self) -> str:
        """`occurrence`, `bout_started` or `bout_ended`."""
        return pl.EVENT_KINDS[self.kind] if self.kind < len(pl.EVENT_KINDS) else "unknown"

    @property
    def is_bout(self) -> bool:
        """The start or the end of a bout of repetitions (`count`, `period_ns` are set)."""
        return self.kind in (pl.EVENT_BOUT_STARTED, pl.EVENT_BOUT_ENDED)

    def to_record(self) -> dict:
        """The event as the JSON record of `articulate listen --json` (docs/ipc.md)."""
        record = {"stream": self.stream_id}
        if self.kind != pl.EVENT_OCCURRENCE:
            record["kind"] = self.kind_name
        record.update({
            "keyword": self.keyword_id,
            "letters": list(self.letters),
            "start_frame": self.start_frame,
            "end_frame": self.end_frame,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
        })
        if self.is_bout:
            record.update({
                "count": self.count,
                "period_ns": self.period_ns,
                "period_spread_ns": self.period_spread_ns,
            })
        record.update({
            "event": self.event_sequence,
            "publish_ns": self.publish_ns,
            "decided_frame": self.decided_frame,
        })
        return record


class EventSubscriber(_Ports):
    """Receives the daemon's unit-motion events.

    Connected once constructed: every event published from then on is received (the events
    service keeps safe overflow on, so a subscriber more than 1024 events behind loses its
    oldest). Events failing the schema check are skipped and counted in `malformed`.
    """

    def __init__(self, service: str = EVENTS_SERVICE, *, node: Optional["iox2.Node"] = None):
        self.service_name = service
        self.malformed = 0
        self._node = node if node is not None else make_node()
        self._service = pubsub_service(self._node, service, pl.UnitMotionEvent, EVENTS_QOS)
        self._subscriber = (
            self._service.subscriber_builder()
            .buffer_size(EVENTS_QOS.subscriber_max_buffer_size)
            .create()
        )
        self._listener = wake_service(self._node, service).listener_builder().create()
        self._pending: List[Event] = []
        # Connect now, so nothing published from here on is lost.
        self._receive_all()

    @property
    def service(self):
        """The events service (iceoryx2 port factory: static and dynamic config)."""
        return self._service

    def _receive_all(self) -> None:
        self._listener.try_wait()
        while True:
            sample = self._subscriber.receive()
            if sample is None:
                return
            event = Event.from_payload(sample.payload().contents)
            sample.delete()
            if event.is_well_formed():
                self._pending.append(event)
            else:
                self.malformed += 1

    def drain(self) -> List[Event]:
        """Every event received so far and not yet returned, without waiting."""
        self._receive_all()
        out, self._pending = self._pending, []
        return out

    def wait(self, timeout: Optional[float] = None) -> Optional[Event]:
        """The next event, waiting up to `timeout` seconds for one (None: forever); None when
        none came in time."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self._receive_all()
            if self._pending:
                return self._pending.pop(0)
            left = 1.0 if deadline is None else deadline - time.monotonic()
            if left < _MIN_WAIT_S:
                return None
            # A bounded wait, so Python's signal handlers run at least once a second.
            self._listener.timed_wait(iox2.Duration.from_secs_f64(min(left, 1.0)))

    def __iter__(self) -> Iterator[Event]:
        """Every event, as it comes, until the process is interrupted."""
        while True:
            event = self.wait()
            if event is not None:
                yield event

    def close(self) -> None:
        """Releases the ports."""
        _delete_ports(self, "_listener", "_subscriber")
