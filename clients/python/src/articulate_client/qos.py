"""The services' names and QoS, exactly as the daemon opens or creates them.

A client that creates a service first must create it with these values, or the daemon's open
fails; a client that opens the daemon's service asks for no more than these. The tests compare
them with `articulate layout` and with the static config of services the daemon created.
"""

from dataclasses import dataclass

#: Default service names (`[ipc]` in config/default.toml).
FRAMES_SERVICE = "articulate/frames"
EVENTS_SERVICE = "articulate/events"


def acks_service_name(frames_service: str) -> str:
    """The acks service of frames service `frames_service`."""
    return f"{frames_service}/acks"


@dataclass(frozen=True)
class PubSubQos:
    """The QoS of a publish-subscribe service."""

    safe_overflow: bool
    subscriber_max_buffer_size: int
    history_size: int
    max_publishers: int
    max_subscribers: int


@dataclass(frozen=True)
class WakeQos:
    """The QoS of the wake-up event service of the same name as each publish-subscribe one."""

    max_notifiers: int
    max_listeners: int


#: Frames: safe overflow off (a full daemon buffer holds the capture back, nothing is lost).
FRAMES_QOS = PubSubQos(False, 1024, 0, 16, 4)
#: Events: safe overflow on (a slow subscriber loses its oldest events, never blocks the daemon).
EVENTS_QOS = PubSubQos(True, 1024, 0, 2, 16)
#: Acks: safe overflow on.
ACKS_QOS = PubSubQos(True, 1024, 0, 4, 16)
#: Every wake-up event service.
WAKE_QOS = WakeQos(18, 18)
