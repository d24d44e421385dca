#!/usr/bin/env bash
# The paper's ablation at this machine's scale: CoMOPPO vs PPO vs P3O, same steps, 2 seeds.
# Two runs at a time on one thread each.
set -u
export OPENBLAS_NUM_THREADS=1
STEPS=${STEPS:-1e6}
# The runs of the committed table were made in session 1; the options below pin the settings
# of that time where the defaults have changed since (epochs, stage trace, fail value, J_C, clip).
run() {  # algo seed
  out=runs/ablation/$1-s$2
  s2r train-teacher --task go1-backflip --algo $1 --envs 256 --rollout 24 --steps "$STEPS" --epochs 4 \
    --stage-trace cut --fail-reward mean --jc-estimate lambda_return --reward-clip 0 \
    --seed $2 --threads 1 --checkpoint-every 60 --out "$out" > "$out.log" 2>&1
}
for algo in comoppo ppo p3o; do
  run $algo 0 &
  run $algo 1 &
  wait
done
