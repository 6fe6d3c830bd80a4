"""Cost of ``LinkClock.stamp`` at a SITL-like message rate.

    python scripts/bench_link_clock.py [--rate-hz 1000] [--speedup 10] [--seconds 20]

A 10x SITL sends a few thousand stamped messages a second; each one goes through
``LinkClock.stamp`` on the link's I/O thread. Prints microseconds per stamp (with a ``now_s``
every tenth message, as the executive reads it) and the clock's measured rate. Before the
clock refitted its window only every 50 ms of host time, this was 360-390 us per stamp at
1 kHz with a 4 s window (a full scan of the window per message); after, 6-15 us, measured in
one run on the same machine.
"""

from __future__ import annotations

import argparse
import time

from flightstack.transport.timing import LinkClock


def main() -> None:
    """Stamp ``rate * seconds`` messages on a simulated host clock and print the cost."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rate-hz", type=float, default=1000.0, help="messages per host second")
    p.add_argument("--speedup", type=float, default=10.0, help="vehicle s per host s")
    p.add_argument("--seconds", type=float, default=20.0, help="host time simulated, s")
    args = p.parse_args()
    host = [0.0]
    clock = LinkClock(host_clock=lambda: host[0])
    n = int(args.rate_hz * args.seconds)
    t0 = time.perf_counter()
    for i in range(n):
        host[0] = i / args.rate_hz
        clock.stamp(host[0] * args.speedup + 0.001 * (i % 7))  # up to 6 ms of link jitter
        if i % 10 == 0:
            clock.now_s()
    us = (time.perf_counter() - t0) / n * 1e6
    print(f"{n} stamps at {args.rate_hz:.0f} Hz: {us:.2f} us per stamp, rate {clock.rate:.4f}")


if __name__ == "__main__":
    main()
