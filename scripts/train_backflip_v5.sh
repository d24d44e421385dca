#!/usr/bin/env bash
# The shipped Go1 back-flip teacher's schedule (exported/go1-backflip-teacher-v5/), as one
# script: a fresh run, then three resumes at the step counts where settings changed
# (docs/results.md, fifth and sixth sessions). Each stage resumes from the last checkpoint, so
# running the script again after a kill continues where it stopped.
#   bash scripts/train_backflip_v5.sh [RUN_DIR]        # ~2 h per 43M steps on 2 cores
set -euo pipefail
RUN=${1:-runs/teacher-v5}
export OPENBLAS_NUM_THREADS=1
resume_or_new() {  # STEPS, then the stage's options
  local steps=$1; shift
  if [ -f "$RUN/checkpoint.pt" ]; then
    s2r train-teacher --resume "$RUN" --steps "$steps" "$@"
  else
    s2r train-teacher --task go1-backflip --envs 1024 --seed 0 --out "$RUN" --steps "$steps" "$@"
  fi
}
# nominal physics, start wait capped at 1.5 s, eta 1; reaches short hops in ~3M steps
resume_or_new 22536192 --randomization off --eta 1 --start-time-max 1.5 \
  --preference energy=0.1 --preference style=0.1 --reward-clip 50
# the released symmetry constraint and eta 0.2: the half turn, then the full flip
resume_or_new 26836992 --symmetry 10 --symmetry-threshold 0.2 --eta 0.2
# Walk-These-Ways randomization
resume_or_new 35905536 --randomization wtw
# the task's full U[0, 5] s start wait
resume_or_new 43352064 --start-time-max 5
s2r eval --checkpoint "$RUN" --episodes 100 --randomization wtw --json
