"""Evaluate the ablation runs and print a Markdown table (mean over seeds)."""

import json
import sys

import numpy as np

from randomization.config import load_randomization
from teacher.evaluate import evaluate

rows = {}
for algo in ("comoppo", "ppo", "p3o"):
    res = []
    for seed in (0, 1):
        r = evaluate(f"runs/ablation/{algo}-s{seed}", 64, load_randomization("wtw"), seed=11)
        res.append(r)
    rows[algo] = res
stages = list(rows["comoppo"][0]["stage_fractions"])
out = {
    a: {
        "success": [r["success_rate"] for r in rs],
        "fail": [r["fail_rate"] for r in rs],
        "stages": {s: [r["stage_fractions"][s] for r in rs] for s in stages},
        "body_contact": [r["mean_costs"]["body_contact"] for r in rs],
        "steps": [r["train_step"] for r in rs],
    }
    for a, rs in rows.items()
}
json.dump(out, open(sys.argv[1], "w"), indent=1)
print("| algo | seeds | steps | success | fail | " + " | ".join(stages) + " | body contact |")
print("|---" * (6 + len(stages)) + "|")
for a, d in out.items():
    cells = [f"{np.mean(d['stages'][s]):.2f}" for s in stages]
    print(
        f"| {a} | 2 | {d['steps'][0]:.2g} | {np.mean(d['success']):.2f} | "
        f"{np.mean(d['fail']):.2f} | "
        + " | ".join(cells)
        + f" | {np.mean(d['body_contact']):.3f} |"
    )
