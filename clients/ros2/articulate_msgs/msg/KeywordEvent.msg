# One unit-motion (keyword) event of the articulate daemon, as `articulate bridge --ros2`
# publishes it: CDR on the topic /articulate/<host>/keyword_events (docs/ipc.md, "Across hosts").
# The fields are those of the JSON record of `articulate listen --json`, in its order.

# The daemon's stream id (one per capture).
uint32 stream
# The keyword (unit motion) id, stable within the stream.
uint32 keyword
# The keyword's letters (elemental-motion states, repeats removed).
uint32[<=32] letters
# Sequence number of the first frame, and one past the last.
uint64 start_frame
uint64 end_frame
# Capture time (CLOCK_MONOTONIC of the capture host, ns) of the first frame, and at the end.
uint64 start_ns
uint64 end_ns
# The event's number within its stream (0, 1, 2, ...).
uint64 event
# When the daemon published it (CLOCK_MONOTONIC of the daemon's host, ns).
uint64 publish_ns
# Sequence number of the frame whose processing decided the event.
uint64 decided_frame
# 0: one occurrence of the keyword; 1: a bout of its repetitions started (the frames span the
# first two); 2: the bout ended (the frames span every repetition).
uint32 kind
# A bout's repetitions so far (1 for an occurrence).
uint32 count
# A bout's mean period and the standard deviation of its periods, ns (0 for an occurrence).
uint64 period_ns
uint64 period_spread_ns
