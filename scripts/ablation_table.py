"""Evaluate the ablation runs and print a Markdown table (mean and per-seed values).

    python scripts/ablation_table.py OUT.json [RUN_ROOT] [EPISODES] [SEEDS]
e.g. python scripts/ablation_table.py exported/ablation-v5/eval.json runs/ablation-v5 100 0,1
Each run's checkpoint is evaluated deterministically under `wtw` (eval seed 11).
"""

import json
import sys

import numpy as np

from randomization.config import load_randomization
from teacher.evaluate import evaluate

out_path = sys.argv[1]
root = sys.argv[2] if len(sys.argv) > 2 else "runs/ablation"
episodes = int(sys.argv[3]) if len(sys.argv) > 3 else 64
seeds = [int(s) for s in (sys.argv[4] if len(sys.argv) > 4 else "0,1").split(",")]
rows = {}
for algo in ("comoppo", "ppo", "p3o"):
    rows[algo] = [
        evaluate(f"{root}/{algo}-s{seed}", episodes, load_randomization("wtw"), seed=11)
        for seed in seeds
    ]
stages = list(rows["comoppo"][0]["stage_fractions"])
costs = list(rows["comoppo"][0]["mean_costs"])
out = {
    a: {
        "seeds": seeds,
        "episodes": episodes,
        "success": [r["success_rate"] for r in rs],
        "fail": [r["fail_rate"] for r in rs],
        "stages": {s: [r["stage_fractions"][s] for r in rs] for s in stages},
        "mean_costs": {c: [r["mean_costs"][c] for r in rs] for c in costs},
        "constraint_satisfaction": [r.get("constraint_satisfaction") for r in rs],
        "steps": [r["train_step"] for r in rs],
    }
    for a, rs in rows.items()
}
with open(out_path, "w") as f:
    json.dump(out, f, indent=1)
print("| algo | seeds | steps | success | fail | " + " | ".join(stages) + " | body contact |")
print("|---" * (6 + len(stages)) + "|")
for a, d in out.items():
    cells = [f"{np.mean(d['stages'][s]):.2f}" for s in stages]
    per_seed = "/".join(f"{x:.2f}" for x in d["success"])
    print(
        f"| {a} | {len(seeds)} | {d['steps'][0]:.3g} | {np.mean(d['success']):.2f} ({per_seed}) | "
        f"{np.mean(d['fail']):.2f} | "
        + " | ".join(cells)
        + f" | {np.mean(d['mean_costs']['body_contact']):.3f} |"
    )
