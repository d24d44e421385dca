"""Training-curve figures in the style of the paper's Fig. 5: stage fractions and success."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np


def read_curve(run_dir: str | Path, smooth: int = 5) -> dict[str, np.ndarray]:
    """Step and the per-update episode metrics of one run's train.csv (NaN where absent)."""
    run_dir = Path(run_dir)
    with open(run_dir / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{run_dir}/train.csv has no rows")
    stages = json.loads((run_dir / "config.json").read_text())["stages"]
    keys = ["success_rate"] + [f"stage{i}" for i in range(len(stages))]
    out = {"step": np.array([float(r["step"]) for r in rows]), "stages": stages}
    for k in keys:
        v = np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])
        out[k] = _smooth(v, smooth)
    return out


def _smooth(v: np.ndarray, k: int) -> np.ndarray:
    """Moving average over the last k valid points (NaN-aware)."""
    out = np.full_like(v, np.nan)
    for i in range(len(v)):  # a loop over log rows, offline
        w = v[max(0, i - k + 1) : i + 1]
        w = w[~np.isnan(w)]
        if len(w):
            out[i] = w.mean()
    return out


def plot_training(
    groups: dict[str, list[str]],
    out: str,
    points: int = 100,
    max_steps: float | None = None,
    min_steps: float | None = None,
) -> dict:
    """One column per stage plus success; a line per group (mean over seeds, band = min-max).

    A group spans the steps all its runs logged (branched runs start late); `max_steps` and
    `min_steps` cut every curve (e.g. a longer reference run beside shorter branches).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = {g: [read_curve(d) for d in dirs] for g, dirs in groups.items()}
    stages = next(iter(curves.values()))[0]["stages"]
    keys = [f"stage{i}" for i in range(len(stages))] + ["success_rate"]
    titles = list(stages) + ["success rate"]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.0 * len(keys), 2.8), sharex=True)
    summary: dict[str, dict] = {}
    for g, runs in curves.items():
        end = min(r["step"][-1] for r in runs)
        if max_steps is not None:
            end = min(end, max_steps)
        start = max([r["step"][0] for r in runs] + [min_steps or 0.0])
        grid = np.linspace(start, end, points)
        summary[g] = {"seeds": len(runs), "steps": float(end), "from_step": float(start)}
        for ax, k, title in zip(axes, keys, titles, strict=True):
            ys = np.stack([np.interp(grid, r["step"], _ffill(r[k])) for r in runs])
            m = ys.mean(0)
            line = ax.plot(grid, m, label=f"{g} ({len(runs)} seeds)")[0]
            ax.fill_between(grid, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.2)
            ax.set_title(title)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel("env steps")
            summary[g][title] = float(m[-1])
    axes[0].set_ylabel("fraction of episode")
    axes[-1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return summary


def _ffill(v: np.ndarray) -> np.ndarray:
    out = v.copy()
    valid = v[~np.isnan(v)]
    last = float(valid[0]) if len(valid) else 0.0  # leading gaps (no episode ended yet)
    for i in range(len(out)):
        if np.isnan(out[i]):
            out[i] = last
        else:
            last = out[i]
    return out
