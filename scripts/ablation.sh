#!/usr/bin/env bash
# The paper's ablation (Fig. 5) at this machine's scale: CoMOPPO, PPO and P3O on the same task,
# terms, randomization and steps, seeds 0 and 1, all six runs at once on one thread each.
# Every run uses the shipped back-flip teacher's final settings (exported/go1-backflip-teacher-v5/
# config.json) from step 0. Resumable: run it again with a larger STEPS and each run continues
# from its last checkpoint (optimizer, normalizers, RNG, step count).
#   STEPS=6e6 bash scripts/ablation.sh          # then: python scripts/ablation_table.py ...
set -u
export OPENBLAS_NUM_THREADS=1
STEPS=${STEPS:-6e6}
OUT=${OUT:-runs/ablation-v5}
SEEDS=${SEEDS:-"0 1"}
mkdir -p "$OUT"
run() {  # algo seed
  dir=$OUT/$1-s$2
  if [ -f "$dir/checkpoint.pt" ]; then
    where=(--resume "$dir")
  else
    where=(--out "$dir")
  fi
  s2r train-teacher --task go1-backflip --algo "$1" --envs 1024 --rollout 24 --steps "$STEPS" \
    --seed "$2" --randomization wtw --eta 0.2 --symmetry 10 --symmetry-threshold 0.2 \
    --reward-clip 50 --preference energy=0.1 --preference style=0.1 --start-time-max 5 \
    --threads 1 --checkpoint-every 300 "${where[@]}" >> "$dir.log" 2>&1
}
for algo in comoppo ppo p3o; do
  for seed in $SEEDS; do
    run "$algo" "$seed" &
  done
done
wait
