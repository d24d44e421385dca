#!/usr/bin/env bash
# The ablation at the point where the shipped run learned the flip: CoMOPPO, PPO and P3O each
# branched (--init-from) from the shipped run's checkpoint at 22,536,192 steps (CoMOPPO's hop
# plateau on nominal physics), with the settings the shipped run resumed with there
# (--symmetry 10 --symmetry-threshold 0.2 --eta 0.2), for the same number of steps, seeds 1 and
# 2, six runs at once on one thread each. The shipped run's own continuation is the CoMOPPO
# seed-0 reference (exported/go1-backflip-teacher-v5/train.csv). Resumable with a larger STEPS.
#   git show c255515:exported/go1-backflip-teacher-v5/checkpoint.pt > runs/v5-22M.pt
#   STEPS=25534464 bash scripts/ablation_branch.sh
set -u
export OPENBLAS_NUM_THREADS=1
BASE=${BASE:-runs/v5-22M.pt}
STEPS=${STEPS:-25534464}
OUT=${OUT:-runs/ablation-branch}
SEEDS=${SEEDS:-"1 2"}
mkdir -p "$OUT"
run() {  # algo seed
  dir=$OUT/$1-s$2
  if [ -f "$dir/checkpoint.pt" ]; then
    where=(--resume "$dir")
  else
    where=(--init-from "$BASE" --algo "$1" --seed "$2" --out "$dir")
  fi
  s2r train-teacher "${where[@]}" --steps "$STEPS" --symmetry 10 --symmetry-threshold 0.2 \
    --eta 0.2 --threads 1 --checkpoint-every 300 >> "$dir.log" 2>&1
}
for algo in comoppo ppo p3o; do
  for seed in $SEEDS; do
    run "$algo" "$seed" &
  done
done
wait
