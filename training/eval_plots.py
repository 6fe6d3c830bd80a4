"""Figures of a paired evaluation (matplotlib, Agg backend; no display needed).

* ``path_length_bars.png`` (paper Fig. 10b): mean total path length with the sample std per
  method, grouped by density;
* ``coverage_vs_distance.png`` (Fig. 10a): explored fraction against distance travelled,
  mean over episodes with a ±1 std band, one panel per density. An episode that has ended
  holds its final fraction (the reference padded finished episodes with 1.0, which
  inflates the tails, reference_spec.md 8.1);
* ``trajectories.png`` (Fig. 11): top views of our best method against Nearest on the same
  world and start, one panel per density.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl

mpl.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.patches import Circle

from training.eval_stats import PAPER_LABELS, density_order, method_order

Curve = tuple[Sequence[float], Sequence[float]]


def plot_path_length_bars(
    summary: Mapping[str, Mapping[str, Mapping[str, Any]]], out: Path
) -> None:
    """Fig. 10b: grouped bars of mean path length ± std (m)."""
    densities = density_order(summary)
    methods = method_order({m for d in densities for m in summary[d]})
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(methods) * len(densities) / 2), 4.8))
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(densities))
    for i, m in enumerate(methods):
        means = [summary[d].get(m, {}).get("mean", np.nan) for d in densities]
        stds = [summary[d].get(m, {}).get("std", 0.0) for d in densities]
        ax.bar(
            x + (i - (len(methods) - 1) / 2) * width,
            means,
            width,
            yerr=stds,
            capsize=2,
            label=PAPER_LABELS.get(m, m),
        )
    ax.set_xticks(x, densities)
    ax.set_xlabel("obstacle density")
    ax.set_ylabel("total path length (m)")
    ax.legend(
        fontsize=7,
        ncol=min(len(methods), 5),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.18),
        frameon=False,
    )
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def mean_curve(
    curves: Sequence[Curve], grid_m: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Mean and std over episodes of the explored fraction at each distance of ``grid_m``.

    Each curve is a step function: the fraction known after the last stop reached within
    that distance; after its end it holds its final value.
    """
    values = np.empty((len(curves), grid_m.size))
    for i, (dist, frac) in enumerate(curves):
        d = np.asarray(dist, dtype=np.float64)
        f = np.asarray(frac, dtype=np.float64)
        idx = np.searchsorted(d, grid_m, side="right") - 1
        values[i] = np.where(idx >= 0, f[np.clip(idx, 0, None)], f[0])
    return values.mean(axis=0), values.std(axis=0)


def plot_coverage(curves: Mapping[str, Mapping[str, Sequence[Curve]]], out: Path) -> None:
    """Fig. 10a: explored fraction against distance travelled (mean ± std)."""
    densities = density_order(curves)
    fig, axes = plt.subplots(1, len(densities), figsize=(4.5 * len(densities), 3.6), squeeze=False)
    for ax, d in zip(axes[0], densities, strict=True):
        longest = max((c[0][-1] for m in curves[d].values() for c in m if len(c[0])), default=1.0)
        grid = np.linspace(0.0, float(longest), 300)
        for m in method_order(curves[d]):
            mean, std = mean_curve(curves[d][m], grid)
            ax.plot(grid, mean, label=PAPER_LABELS.get(m, m), lw=1.2)
            ax.fill_between(grid, mean - std, mean + std, alpha=0.15)
        ax.set_title(f"{d} density")
        ax.set_xlabel("distance travelled (m)")
        ax.set_ylabel("explored fraction")
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_trajectories(
    trajectories: Mapping[str, Mapping[str, Any]], methods: Sequence[str], out: Path
) -> None:
    """Fig. 11: top views of ``methods`` (e.g. best and Nearest) on each density's world.

    Args:
        trajectories: density -> {"poles": (n, 2), "pole_radius_m", "arena_side_m",
            "start": (x, y), "paths": method -> (k, 2) polyline, "lengths": method -> m}.
        methods: The methods to draw (missing ones are skipped).
        out: PNG path.
    """
    densities = density_order(trajectories)
    fig, axes = plt.subplots(1, len(densities), figsize=(4.5 * len(densities), 4.6), squeeze=False)
    colours = ["tab:red", "tab:blue", "tab:green", "tab:purple"]
    for ax, d in zip(axes[0], densities, strict=True):
        rec = trajectories[d]
        half = float(rec["arena_side_m"]) / 2.0
        for x, y in np.asarray(rec["poles"]).reshape(-1, 2):
            ax.add_patch(Circle((x, y), float(rec["pole_radius_m"]), color="0.3"))
        for colour, m in zip(colours, methods, strict=False):
            path = np.asarray(rec["paths"].get(m, []), dtype=np.float64).reshape(-1, 2)
            if path.size:
                length = rec["lengths"].get(m, float("nan"))
                ax.plot(
                    path[:, 0],
                    path[:, 1],
                    color=colour,
                    lw=1.0,
                    alpha=0.85,
                    label=f"{PAPER_LABELS.get(m, m)} ({length:.1f} m)",
                )
        ax.plot(*rec["start"], marker="*", color="k", ms=10, ls="none", label="start")
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
        ax.set_title(f"{d} density")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
