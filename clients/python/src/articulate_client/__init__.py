"""Python client of the `articulate` daemon over iceoryx2 shared memory.

Publish frames of a capture stream and receive unit-motion events:

    from articulate_client import FramePublisher, EventSubscriber

    pub = FramePublisher(stream_id=0)            # service "articulate/frames"
    pub.wait_for_daemon(timeout=10)
    pub.send([0.1] * 16)                          # stamped with CLOCK_MONOTONIC now

    for event in EventSubscriber():               # service "articulate/events"
        print(event.keyword_id, event.letters, event.start_frame, event.end_frame)

The payloads (`Frame`, `UnitMotionEvent`, `FrameAck`) are ctypes structures with the daemon's
exact layout and type names; the services are opened, or created with exactly the daemon's QoS.
The bindings must be iceoryx2 0.10.0, the version the daemon is built with.
"""

from .payload import (
    ACK_SCHEMA_VERSION,
    EVENT_BOUT_ENDED,
    EVENT_BOUT_STARTED,
    EVENT_KINDS,
    EVENT_OCCURRENCE,
    EVENT_SCHEMA_VERSION,
    FRAME_CHECKPOINT,
    FRAME_GAP,
    FRAME_RELIABLE,
    MAX_LETTERS,
    MAX_VALUES,
    PAYLOADS,
    SCHEMA_VERSION,
    Frame,
    FrameAck,
    UnitMotionEvent,
)
from .pose import N_POSE_LANDMARKS, N_POSE_VALUES, pose_frame
from .ports import (
    Event,
    EventSubscriber,
    FramePublisher,
    NotDelivered,
    make_node,
    monotonic_ns,
)
from .qos import (
    ACKS_QOS,
    EVENTS_QOS,
    EVENTS_SERVICE,
    FRAMES_QOS,
    FRAMES_SERVICE,
    WAKE_QOS,
    acks_service_name,
)

__version__ = "0.1.0"
