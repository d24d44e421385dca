"""plot-training: the Fig. 5 curves' mean over seeds and the --max-steps cut."""

import csv
import json

import pytest

from teacher.plots import plot_training


def _run(tmp_path, name, steps, success):
    d = tmp_path / name
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"stages": ["stand", "air"]}))
    with open(d / "train.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["step", "success_rate", "stage0", "stage1"])
        w.writeheader()
        for i, s in enumerate(steps):
            w.writerow(
                {
                    "step": s,
                    "success_rate": success * i / (len(steps) - 1),
                    "stage0": 1.0,
                    "stage1": 0.0,
                }
            )
    return str(d)


def test_mean_over_seeds_and_max_steps(tmp_path):
    steps = [1e6 * k for k in range(11)]
    a = [_run(tmp_path, "a0", steps, 1.0), _run(tmp_path, "a1", steps, 0.0)]
    b = [_run(tmp_path, "b0", steps[:6], 0.0)]  # shorter: the label ends at its shortest run
    out = tmp_path / "fig.png"
    s = plot_training({"a": a, "b": b}, str(out))
    assert out.stat().st_size > 1000
    assert s["a"]["steps"] == 1e7 and s["b"]["steps"] == 5e6
    # last point of the 5-row moving average, mean over the two seeds (1.0 and 0.0 ramps)
    assert s["a"]["success rate"] == pytest.approx(0.5 * (0.6 + 0.7 + 0.8 + 0.9 + 1.0) / 5)
    s = plot_training({"a": a, "b": b}, str(out), max_steps=4e6)
    assert s["a"]["steps"] == 4e6 and s["b"]["steps"] == 4e6
    assert s["a"]["success rate"] == pytest.approx(0.5 * (0.0 + 0.1 + 0.2 + 0.3 + 0.4) / 5)
    assert s["a"]["from_step"] == 0
    # a branch that starts late spans its own steps; min_steps starts every curve later
    c = [_run(tmp_path, "c0", steps[7:], 1.0)]
    s = plot_training({"a": a, "c": c}, str(out), min_steps=2e6)
    assert s["a"]["from_step"] == 2e6 and s["c"]["from_step"] == 7e6
