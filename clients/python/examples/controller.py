#!/usr/bin/env python3
"""A controller in Python: reacts to unit motions (keyword ids) as the daemon publishes them.

    python controller.py --on 3=wave --on 7=lift

For each event it prints the keyword, its letters and span, and two latencies on
CLOCK_MONOTONIC, the clock of the daemon and of the capture:
  - `decided`: frames between the end of the motion and the frame whose processing decided it
    (`decided_frame - end_frame`, the settle delay; in seconds at --rate);
  - `delivery`: from the daemon's publish stamp (`publish_ns`) to this process receiving it.
A keyword named with --on runs its action (here: prints its name); a real controller would
move a robot or a cursor there.
"""

import argparse
import signal
import sys

from articulate_client import EVENTS_SERVICE, EventSubscriber, monotonic_ns


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--service", default=EVENTS_SERVICE, help=f"events service ({EVENTS_SERVICE})")
    p.add_argument("--rate", type=float, default=60.0, help="the capture's frame rate in Hz (60)")
    p.add_argument("--on", action="append", default=[], metavar="ID=ACTION",
                   help="an action for keyword ID (repeatable)")
    p.add_argument("--count", type=int, default=0, help="exit after this many events (0: never)")
    args = p.parse_args()
    actions = {}
    for spec in args.on:
        kw, _, action = spec.partition("=")
        actions[int(kw)] = action or f"keyword {kw}"
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    n = 0
    with EventSubscriber(args.service) as events:
        print(f"listening on {args.service}", file=sys.stderr, flush=True)
        try:
            for e in events:
                delivery_us = (monotonic_ns() - e.publish_ns) / 1e3
                settle_s = (e.decided_frame - e.end_frame) / args.rate
                letters = " ".join(map(str, e.letters))
                print(f"stream {e.stream_id} event {e.event_sequence} keyword {e.keyword_id:>3} "
                      f"[{letters}] frames {e.start_frame}..{e.end_frame} "
                      f"decided +{settle_s:.2f} s, delivery {delivery_us:.0f} us", flush=True)
                if e.keyword_id in actions:
                    print(f"  -> {actions[e.keyword_id]}", flush=True)
                n += 1
                if args.count and n >= args.count:
                    break
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
