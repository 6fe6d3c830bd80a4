# ruff: noqa: T201 (a command-line script: it prints its table)
"""Print the Markdown table and summary of an acceptance run (``docs/acceptance.md``'s format).

    python scripts/acceptance_table.py runs/NAME/acceptance.json

Reads what ``scripts/sitl_acceptance.py`` wrote; computes nothing the run did not record
except the summary figures (pass count, mean and range of the path ratio, extremes).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl_acceptance import env_self_agreement, verdict  # a sibling script, not a package

HEADER = (
    "| link | seed | landed | reason | coverage | collisions | explored m | env m (median of 8) "
    "| env range | ratio | airframe env m | ratio | flight s | wall s | in-flight p99 ms "
    "| verdict |"
)


def _row(r: dict[str, Any]) -> str:
    """One table row of a mission record."""
    env = r.get("env_paths_m") or []
    span = f"{min(env):.1f}-{max(env):.1f}" if env else "-"
    fails = verdict(r)
    cells = [
        r["link"],
        str(r["seed"]),
        str(bool(r.get("landed"))),
        str(r.get("termination_reason")),
        f"{100 * (r.get('coverage') or 0.0):.1f} %",
        str(r.get("collisions")),
        f"{r.get('exploration_path_m') or 0.0:.1f}",
        f"{r.get('env_path_m') or 0.0:.1f}",
        span,
        f"{r.get('profile_path_ratio') or 0.0:.2f}",
        f"{r.get('vehicle_env_path_m') or 0.0:.1f}",
        f"{r.get('vehicle_path_ratio') or 0.0:.2f}",
        f"{r.get('flight_time_s') or 0.0:.0f}",
        f"{r.get('wall_time_s') or 0.0:.1f}",
        f"{r['latency_ms']['total_ms']['p99']:.1f}" if r.get("latency_ms") else "-",
        "pass" if not fails else "; ".join(fails),
    ]
    return "| " + " | ".join(cells) + " |"


def summary(rows: list[dict[str, Any]]) -> str:
    """The figures quoted under a table."""
    ratios = [r["path_ratio"] for r in rows if r.get("path_ratio") is not None]
    passing = sum(not verdict(r) for r in rows)
    explored = [r.get("exploration_path_m") or 0.0 for r in rows]
    p99 = [r["latency_ms"]["total_ms"]["p99"] for r in rows if r.get("latency_ms")]
    within, total = env_self_agreement(rows)
    return (
        f"{passing}/{len(rows)} rows pass; path ratio mean {statistics.mean(ratios):.3f}, "
        f"range {min(ratios):.2f}-{max(ratios):.2f}; "
        f"explored mean {statistics.mean(explored):.1f} m; "
        f"coverage >= {100 * min(r.get('coverage') or 0.0 for r in rows):.1f} %; "
        f"collisions {sum(r.get('collisions') or 0 for r in rows)}; "
        f"wall <= {max(r.get('wall_time_s') or 0.0 for r in rows):.1f} s; "
        f"decisions {min(r.get('decisions') or 0 for r in rows)}-"
        f"{max(r.get('decisions') or 0 for r in rows)}; "
        f"in-flight p99 {min(p99):.1f}-{max(p99):.1f} ms; "
        f"the env's own draws within 15 % of their median {within}/{total}"
    )


def main(argv: list[str] | None = None) -> int:
    """Print the table of one acceptance.json."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("acceptance", type=Path, help="acceptance.json of a run")
    args = p.parse_args(argv)
    rows = json.loads(args.acceptance.read_text())
    print(HEADER)
    print("|" + "---|" * HEADER.count(" | ") + "---|")
    for r in rows:
        print(_row(r))
    print()
    print(summary(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
