"""Evaluate ablation runs and print a Markdown table (mean over seeds, per-seed success).

    python scripts/ablation_table.py --root runs/ablation-v5 --seeds 0,1 --episodes 100 \
        --randomization wtw --out exported/ablation-v5/eval_wtw.json [--ref LABEL=CKPT ...]
Runs are ROOT/{comoppo,ppo,p3o}-s{SEED}; each checkpoint is evaluated deterministically
(eval seed 11). --ref adds a single checkpoint as its own row (e.g. the shipped run).
"""

import argparse
import json

import numpy as np

from randomization.config import load_randomization
from teacher.evaluate import evaluate

ap = argparse.ArgumentParser()
ap.add_argument("--root", default="runs/ablation")
ap.add_argument("--seeds", default="0,1")
ap.add_argument("--episodes", type=int, default=64)
ap.add_argument("--randomization", default="wtw")
ap.add_argument("--out", required=True)
ap.add_argument("--ref", action="append", default=[], help="LABEL=CKPT")
args = ap.parse_args()
seeds = [int(s) for s in args.seeds.split(",")]
rand = load_randomization(args.randomization)
runs = {a: [f"{args.root}/{a}-s{s}" for s in seeds] for a in ("comoppo", "ppo", "p3o")}
for spec in args.ref:
    label, path = spec.split("=", 1)
    runs[label] = [path]
rows = {a: [evaluate(p, args.episodes, rand, seed=11) for p in ps] for a, ps in runs.items()}
stages = list(rows["comoppo"][0]["stage_fractions"])
costs = list(rows["comoppo"][0]["mean_costs"])
out = {
    a: {
        "runs": runs[a],
        "episodes": args.episodes,
        "randomization": args.randomization,
        "success": [r["success_rate"] for r in rs],
        "fail": [r["fail_rate"] for r in rs],
        "stages": {s: [r["stage_fractions"][s] for r in rs] for s in stages},
        "mean_costs": {c: [r["mean_costs"][c] for r in rs] for c in costs},
        "constraint_satisfaction": [r["constraint_satisfaction"] for r in rs],
        "steps": [r["train_step"] for r in rs],
    }
    for a, rs in rows.items()
}
with open(args.out, "w") as f:
    json.dump(out, f, indent=1)
head = ["algo", "runs", "steps", "success (per run)", "fail", *stages, "body contact sat."]
print("| " + " | ".join(head) + " |")
print("|---" * len(head) + "|")
for a, d in out.items():
    cells = [f"{np.mean(d['stages'][s]):.3f}" for s in stages]
    per = "/".join(f"{x:.2f}" for x in d["success"])
    sat = np.mean([c["body_contact"] for c in d["constraint_satisfaction"]])
    print(
        f"| {a} | {len(d['runs'])} | {d['steps'][0]:,} | {np.mean(d['success']):.2f} ({per}) | "
        f"{np.mean(d['fail']):.2f} | " + " | ".join(cells) + f" | {sat:.2f} |"
    )
