"""``flightstack linktest``: fly the pre-mission link check against a vehicle and report it.

``python -m flightstack linktest --link URI [--json] [--timeout S] [--mocap URI]`` connects,
arms, takes off to 1 m, holds, moves 1 m toward the most open direction the rangefinders show,
checks the ranges, lands and disarms (``linktest_sequence``), then prints a pass/fail line per
check with the measured setpoint rate and setpoint-to-telemetry latency. The exit status is 0
only when every check passed (range checks on a vehicle without rangefinders count as
skipped, not failed); ``--json`` prints the report as one JSON object instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from flightstack.app.linktest_checks import (
    CheckResult,
    CheckStatus,
    LinktestConfig,
    SequenceOutcome,
    WorldModel,
)
from flightstack.app.linktest_sequence import run_sequence
from flightstack.app.wiring import Closeable, make_vehicle, open_mocap, start_mocap_relay
from flightstack.core.errors import FlightstackError
from flightstack.core.hints import with_hint

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinktestReport:
    """The result of one link test.

    Attributes:
        uri: The link URI tested.
        protocol: The vehicle's protocol ("" when the link never opened).
        autopilot: The vehicle's autopilot.
        checks: One result per step.
        setpoint_rate_hz: Measured mean setpoint rate, Hz (vehicle clock).
        setpoint_max_gap_s: Largest gap between setpoints, s.
        latency_s: Setpoint-to-telemetry latency, s.
        messages: Vehicle messages and failsafe notices seen during the run.
        wall_s: Wall-clock duration of the test, s.
        json_out: Render as JSON rather than text.
    """

    uri: str
    protocol: str = ""
    autopilot: str = ""
    checks: tuple[CheckResult, ...] = ()
    setpoint_rate_hz: float | None = None
    setpoint_max_gap_s: float | None = None
    latency_s: float | None = None
    messages: tuple[str, ...] = field(default_factory=tuple)
    wall_s: float = 0.0
    json_out: bool = False

    @property
    def passed(self) -> bool:
        """True when there are checks and each passed or was skipped."""
        ok = (CheckStatus.PASS, CheckStatus.SKIP)
        return bool(self.checks) and all(c.status in ok for c in self.checks)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return {
            "uri": self.uri,
            "passed": self.passed,
            "protocol": self.protocol,
            "autopilot": self.autopilot,
            "setpoint_rate_hz": _rounded(self.setpoint_rate_hz, 2),
            "setpoint_max_gap_s": _rounded(self.setpoint_max_gap_s, 4),
            "latency_s": _rounded(self.latency_s, 4),
            "wall_s": round(self.wall_s, 3),
            "checks": [
                {
                    "name": c.name,
                    "status": c.status.value,
                    "detail": c.detail,
                    "duration_s": round(c.duration_s, 3),
                }
                for c in self.checks
            ],
            "messages": list(self.messages),
        }

    def to_text(self) -> str:
        """The human-readable report."""
        head = f"linktest {self.uri}"
        if self.protocol:
            head += f"  ({self.autopilot} over {self.protocol})"
        lines = [head]
        for c in self.checks:
            lines.append(
                f"  {c.status.value.upper():7s} {c.name:18s} {c.duration_s:6.1f} s  {c.detail}"
            )
        rate = "n/a" if self.setpoint_rate_hz is None else f"{self.setpoint_rate_hz:.1f} Hz"
        gap = (
            ""
            if self.setpoint_max_gap_s is None
            else f" (worst gap {self.setpoint_max_gap_s * 1e3:.0f} ms)"
        )
        latency = "n/a" if self.latency_s is None else f"{self.latency_s * 1e3:.0f} ms"
        lines.append(f"  setpoint rate {rate}{gap}; setpoint-to-telemetry latency {latency}")
        counts = {s: sum(c.status is s for c in self.checks) for s in CheckStatus}
        summary = ", ".join(f"{n} {s.value}" for s, n in counts.items() if n)
        verdict = "PASS" if self.passed else "FAIL"
        lines.append(f"RESULT: {verdict} ({summary}; {self.wall_s:.1f} s wall)")
        lines.extend(f"  vehicle: {m}" for m in self.messages[-10:])
        return "\n".join(lines)

    def render(self) -> str:
        """JSON (one object) when ``json_out``, else text."""
        return json.dumps(self.to_dict()) if self.json_out else self.to_text()


def _rounded(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def report_from_outcome(
    uri: str, outcome: SequenceOutcome, wall_s: float, json_out: bool
) -> LinktestReport:
    """Wrap a sequence outcome into a report."""
    return LinktestReport(
        uri,
        outcome.protocol,
        outcome.autopilot,
        tuple(outcome.checks),
        outcome.setpoint_rate_hz,
        outcome.setpoint_max_gap_s,
        outcome.latency_s,
        tuple(outcome.messages),
        wall_s,
        json_out,
    )


def run_linktest(
    uri: str,
    *,
    timeout_s: float,
    json_out: bool,
    config: LinktestConfig | None = None,
    mocap_uri: str | None = None,
    world: WorldModel | None = None,
    **vehicle_opts: object,
) -> LinktestReport:
    """Open the vehicle a URI names, fly the link-test sequence, close it, return the report.

    Args:
        uri: Link URI (``mavlink:...``, ``crazyflie:...``, ``fake:``).
        timeout_s: Time allowed to connect, and then to become ready to fly, s.
        json_out: The report renders as JSON.
        config: Sequence parameters (``ready_timeout_s`` is replaced by ``timeout_s``).
        mocap_uri: A mocap source to relay to the vehicle during the test.
        world: Ground truth for the range check (tests); None checks self-consistency.
        **vehicle_opts: Bridge options.

    Returns:
        The report; a link that cannot even be built gives a report whose ``connect`` check
        failed with the typed error's message.
    """
    t0 = time.monotonic()
    cfg = dataclasses.replace(config or LinktestConfig(), ready_timeout_s=timeout_s)
    closers: list[Closeable] = []
    try:
        vehicle = make_vehicle(uri, **vehicle_opts)
        closers.append(vehicle)
        if mocap_uri is not None:
            source = open_mocap(mocap_uri)
            closers.append(source)
            closers.append(start_mocap_relay(source, vehicle))
        outcome = run_sequence(vehicle, cfg, world=world, connect_timeout_s=timeout_s)
    except FlightstackError as e:
        detail = with_hint(f"{type(e).__name__}: {e}", e)
        failed = CheckResult("connect", CheckStatus.FAIL, detail)
        return LinktestReport(
            uri, checks=(failed,), wall_s=time.monotonic() - t0, json_out=json_out
        )
    finally:
        for closer in reversed(closers):
            closer.close()
    return report_from_outcome(uri, outcome, time.monotonic() - t0, json_out)


def build_parser() -> argparse.ArgumentParser:
    """The ``linktest`` argument parser (the CLI embeds it as a sub-command)."""
    parser = argparse.ArgumentParser(
        prog="flightstack linktest", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--link", required=True, help="link URI, e.g. mavlink:udpin:0.0.0.0:14550")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")
    parser.add_argument(
        "--timeout",
        type=float,
        default=60.0,
        help="connect / ready timeout, s (default: %(default)s)",
    )
    parser.add_argument(
        "--mocap",
        default=None,
        help="mocap source URI to relay to the vehicle, e.g. motioncapture:optitrack:HOST:cf1 "
        "(default: none)",
    )
    parser.add_argument(
        "--height",
        type=float,
        default=1.0,
        help="take-off height above the ground, m (default: %(default)s)",
    )
    parser.add_argument("--verbose", action="store_true", help="log bridge progress to stderr")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the link test from the command line; returns the exit status (0: all passed)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr)
    config = LinktestConfig(takeoff_height_m=args.height)
    report = run_linktest(
        args.link, timeout_s=args.timeout, json_out=args.json, config=config, mocap_uri=args.mocap
    )
    sys.stdout.write(report.render() + "\n")
    return 0 if report.passed else 1


if __name__ == "__main__":
    sys.exit(main())
