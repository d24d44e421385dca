#!/usr/bin/env bash
# Package a trained Go1 back-flip teacher and run the rest of the pipeline on it:
# eval, distill, export, deploy on all three backends, compare. Writes under exported/.
#   bash scripts/ship_backflip.sh RUN_DIR [DISTILL_STEPS]
set -euo pipefail
RUN=${1:?teacher run directory}
DSTEPS=${2:-3e6}
export OPENBLAS_NUM_THREADS=1
T=exported/go1-backflip-teacher
S=exported/go1-backflip-student
mkdir -p $T $S runs
# the teacher: full resumable checkpoint, curve, config, evaluation, Fig. 3
cp $RUN/checkpoint.pt $RUN/train.csv $RUN/config.json $T/
s2r eval --checkpoint $T/checkpoint.pt --episodes 100 --randomization wtw --json \
  --out $T/eval_wtw.json --plot $T/fig3.png > /dev/null
# the student: alternating-action DAgger from the teacher
rm -rf runs/student-ship
s2r distill --teacher $T/checkpoint.pt --out runs/student-ship --steps "$DSTEPS" --envs 1024 \
  --warmup 5e5 --interval 1e5 --update-every 1e5 --iterations 50 --batch 8192 \
  > runs/student-ship.log 2>&1
cp runs/student-ship/distill.csv runs/student-ship/config.json $S/
s2r export onnx --checkpoint runs/student-ship --out $S.onnx | tee $S/export.txt
python -c "
import torch, sys
ck = torch.load('runs/student-ship/checkpoint.pt', weights_only=False)
keep = {k: v for k, v in ck.items() if k not in ('optim', 'torch_rng', 'gen_rng', 'env_rng')}
torch.save(keep, '$S/policy.pt')"
s2r eval --checkpoint runs/student-ship --episodes 100 --randomization wtw --json \
  --out $S/eval_wtw.json --plot $S/fig3.png > /dev/null
s2r bench policy --onnx $S.onnx --checkpoint runs/student-ship/checkpoint.pt --json \
  > $S/bench_policy.json
# deploy: mock, udp against the fake robot on loopback, can against the fake motor bus
s2r deploy --robot go1 --backend mock --policy $S.onnx --duration 8 --trigger-after 2 \
  --log runs/deploy-mock | tee $S/deploy_mock.txt
s2r fake-robot --protocol udp --port 8017 -o friction=0.8 --duration 60 > runs/fake-udp.log 2>&1 &
FAKE=$!
sleep 3
s2r deploy --robot go1 --backend udp --policy $S.onnx --duration 8 --trigger-after 2 \
  -o robot_ip=127.0.0.1 -o robot_port=8017 -o local_port=0 --log runs/deploy-udp \
  | tee $S/deploy_udp.txt
kill -TERM $FAKE; wait $FAKE || true
cat runs/fake-udp.log >> $S/deploy_udp.txt
python scripts/deploy_can_fake.py -o friction=0.8 -- --policy $S.onnx --duration 8 \
  --trigger-after 2 --log runs/deploy-can | tee $S/deploy_can.txt
# replay comparisons (Fig. 4 style), nominal and perturbed sim
for b in mock udp can; do
  s2r compare --log runs/deploy-$b --out $S/compare-$b > $S/compare-$b.txt
done
s2r compare --log runs/deploy-mock --out $S/compare-mock-perturbed \
  --randomization motor_strength=0.85,friction=0.3 > $S/compare-mock-perturbed.txt
echo ship done
