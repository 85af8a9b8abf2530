#!/usr/bin/env python3
"""A capture process in Python: publishes the rows of a CSV file to the articulate daemon.

    python replay_csv.py ../../../examples/data/synthetic_units.csv --speed 1

The CSV is what `articulate replay` reads: a header row naming the channels, then one frame per
row. Frame t is stamped t0 + t / file_rate on CLOCK_MONOTONIC (as `articulate replay` does) and
published at `speed` times the file's rate (0: as fast as the daemon takes frames). Frames carry
flags 0 (the daemon's non-reliable rules: nothing is re-sent after a daemon restart; use
`articulate replay` for exactly-once delivery). At the end it waits for the daemon to
acknowledge the last frame, then prints `sent N frames`.
"""

import argparse
import signal
import sys
import time

import numpy as np

from articulate_client import FRAMES_SERVICE, FramePublisher, monotonic_ns


def read_csv(path: str) -> np.ndarray:
    """The frames of a CSV recording: rows x channels, the header row skipped."""
    rows = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64, ndmin=2)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", help="CSV recording (header row, one frame per row)")
    p.add_argument("--file-rate", type=float, default=60.0, help="frame rate in Hz (60)")
    p.add_argument("--speed", type=float, default=1.0, help="multiple of real time (0: at once)")
    p.add_argument("--stream", type=int, default=0, help="stream id (0)")
    p.add_argument("--service", default=FRAMES_SERVICE, help=f"frames service ({FRAMES_SERVICE})")
    p.add_argument("--wait-s", type=float, default=30.0, help="seconds to wait for a daemon (30)")
    args = p.parse_args()
    if not (args.file_rate > 0 and args.speed >= 0):
        p.error("--file-rate must be positive and --speed at least 0")
    # SIGTERM ends the process as SIGINT does, through the ports' cleanup.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    frames = read_csv(args.file)
    with FramePublisher(args.stream, args.service) as pub:
        if not pub.wait_for_daemon(args.wait_s):
            print(f"error: no daemon subscribed to {args.service} within {args.wait_s} s",
                  file=sys.stderr)
            return 2
        period_ns = 1e9 / args.file_rate
        t0 = monotonic_ns()
        start = time.monotonic()
        for t, row in enumerate(frames):
            if args.speed > 0:
                due = start + t / (args.file_rate * args.speed)
                time.sleep(max(0.0, due - time.monotonic()))
            pub.send_delivered(row, capture_ns=t0 + int(t * period_ns), timeout=args.wait_s)
        secs = time.monotonic() - start
        print(f"sent {len(frames)} frames of {args.file} in {secs:.2f} s", flush=True)
        if len(frames) and not pub.wait_processed(pub.sequence - 1, args.wait_s):
            print(f"error: the daemon did not acknowledge frame {pub.sequence - 1} within "
                  f"{args.wait_s} s", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
