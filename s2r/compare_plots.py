"""Figures of `s2r compare` in the paper's Fig. 4 style: one leg's hip, thigh and knee and the
body roll and pitch over time, the log solid and the simulation dotted, the log's stages shaded
(the simulation's stage entries as dotted lines of the same colours)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:
    from s2r.compare import Comparison, RunInfo, Stages
    from s2r.robots import RobotSpec
    from s2r.tasks.base import Task

STAGE_COLORS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3")
JOINT_LABELS = ("hip", "thigh", "knee")
PAD_S = 0.25


def _segments(st: Stages, t: np.ndarray, end: float) -> list[tuple[int, float, float]]:
    """(stage, t_start, t_end) runs of a stage sequence sampled at st.rows."""
    out: list[tuple[int, float, float]] = []
    for j, (row, s) in enumerate(zip(st.rows, st.stage, strict=True)):
        t1 = t[st.rows[j + 1]] if j + 1 < len(st.rows) else end
        if out and out[-1][0] == s:
            out[-1] = (s, out[-1][1], t1)
        else:
            out.append((int(s), float(t[row]), float(t1)))
    return out


def plot_leg(
    path: str | Path, res: Comparison, leg: str, joints: list[int], robot: RobotSpec,
    task: Task | None, info: RunInfo,
) -> None:  # fmt: skip
    """One figure: the leg's joints and the body roll and pitch, log vs simulation."""
    t, s = res.t, res.summary
    rows = np.flatnonzero(res.window)
    lo = max(t[info.first], t[rows[0]] - PAD_S) if len(rows) else t[info.first]
    hi = min(t[-1], t[rows[-1]] + PAD_S) if len(rows) else t[-1]
    view = (t >= lo) & (t <= hi)
    n_ax = len(joints) + 2
    fig, axes = plt.subplots(n_ax, 1, figsize=(7.5, 1.55 * n_ax + 1.0), sharex=True)
    series = [(res.log.q[:, j], res.sim.q[:, j], f"{leg} {JOINT_LABELS[k]}" if k < 3 else
               robot.joint_names[j], "rad") for k, j in enumerate(joints)]  # fmt: skip
    series += [(res.angles[0][:, 0], res.angles[1][:, 0], "body roll", "rad"),
               (res.angles[0][:, 1], res.angles[1][:, 1], "body pitch", "rad")]  # fmt: skip
    rm = s["rmse"]
    errs = [rm["q"][robot.joint_names[j]] for j in joints] + [rm["roll"], rm["pitch"]]
    st_log, st_sim = res.stages
    zero = _zero(res, info)
    for ax, (a, b, name, unit), e in zip(axes, series, errs, strict=True):
        ax.plot(t[view], a[view], "-", color="k", lw=1.3, label="log")
        ax.plot(t[view], b[view], ":", color="#d62728", lw=1.8, label="simulation")
        ax.set_ylabel(f"{name}\n({unit})", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25, lw=0.5)
        if e is not None:
            ax.text(0.995, 0.04, f"RMSE {e:.3g}", transform=ax.transAxes, ha="right",
                    va="bottom", fontsize=7, color="#555555")  # fmt: skip
        if st_log is not None and task is not None:
            end = t[rows[-1]] if len(rows) else hi
            for k, t0, t1 in _segments(st_log, t, end):
                ax.axvspan(t0, t1, color=STAGE_COLORS[k % len(STAGE_COLORS)], alpha=0.13, lw=0)
            for name_st, te in st_sim.entries.items():
                if te is not None and lo <= te - zero <= hi:
                    k = task.stages.index(name_st)
                    ax.axvline(te - zero, color=STAGE_COLORS[k % len(STAGE_COLORS)], ls=":",
                               lw=1.2)  # fmt: skip
    axes[-1].set_xlabel(f"time since the {s['time']['zero']} (s)", fontsize=8)
    axes[-1].set_xlim(lo, hi)
    handles, labels = axes[0].get_legend_handles_labels()
    if st_log is not None and task is not None:
        from matplotlib.patches import Patch

        seen = sorted(
            {k for k, _, _ in _segments(st_log, t, hi)}
            | {task.stages.index(n) for n, v in st_sim.entries.items() if v is not None}
        )
        handles += [Patch(color=STAGE_COLORS[k % len(STAGE_COLORS)], alpha=0.35)
                    for k in seen]  # fmt: skip
        labels += [task.stages[k] for k in seen]
    fig.legend(handles, labels, loc="upper center", ncol=min(8, len(labels)), fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 0.985))  # fmt: skip
    succ = s.get("success") or {}
    tail = (f"; success log {succ['log']['success']}, sim {succ['sim']['success']}"
            if succ else "")  # fmt: skip
    fig.suptitle(f"{Path(s['log']).name}: {s['mode']}, physics {s['randomization']}{tail}",
                 fontsize=9, y=0.945)  # fmt: skip
    fig.text(0.5, 0.005, "log solid, simulation dotted; shaded: stages of the log, dotted "
             "lines: stage entries of the simulation", ha="center", fontsize=7,
             color="#555555")  # fmt: skip
    fig.tight_layout(rect=(0, 0.02, 1, 0.93))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _zero(res: Comparison, info: RunInfo) -> float:
    """Trace time of t = 0 (stage entries are in trace time)."""
    return float(info.t[info.first] - res.t[info.first])
