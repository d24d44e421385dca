#!/usr/bin/env bash
# Package a trained Go1 back-flip teacher and run the rest of the pipeline on it:
# eval, distill, export, deploy on all three backends, compare. Writes under exported/.
#   bash scripts/ship_backflip.sh RUN_DIR [DISTILL_STEPS]
# A dry run elsewhere, small: T=/tmp/x/t S=/tmp/x/s R=/tmp/x/runs EPISODES=4 WARMUP=1e4 \
#   INTERVAL=5e3 UPDATE=1e4 ENVS=64 bash scripts/ship_backflip.sh RUN 3e4
set -euo pipefail
RUN=${1:?teacher run directory}
DSTEPS=${2:-3e6}
export OPENBLAS_NUM_THREADS=1
T=${T:-exported/go1-backflip-teacher}
S=${S:-exported/go1-backflip-student}
R=${R:-runs}
EPISODES=${EPISODES:-100}
ENVS=${ENVS:-1024}
WARMUP=${WARMUP:-5e5}
INTERVAL=${INTERVAL:-1e5}
UPDATE=${UPDATE:-1e5}
mkdir -p $T $S $R
# the teacher: full resumable checkpoint, curve, config, evaluation, Fig. 3
cp $RUN/checkpoint.pt $RUN/train.csv $RUN/config.json $T/
s2r eval --checkpoint $T/checkpoint.pt --episodes $EPISODES --randomization wtw --json \
  --out $T/eval_wtw.json --plot $T/fig3.png > /dev/null
# the student: alternating-action DAgger from the teacher
rm -rf $R/student-ship
s2r distill --teacher $T/checkpoint.pt --out $R/student-ship --steps "$DSTEPS" --envs $ENVS \
  --warmup $WARMUP --interval $INTERVAL --update-every $UPDATE --iterations 50 --batch 8192 \
  > $R/student-ship.log 2>&1
cp $R/student-ship/distill.csv $R/student-ship/config.json $S/
s2r export onnx --checkpoint $R/student-ship --out $S.onnx | tee $S/export.txt
python -c "
import torch, sys
ck = torch.load('$R/student-ship/checkpoint.pt', weights_only=False)
keep = {k: v for k, v in ck.items() if k not in ('optim', 'torch_rng', 'gen_rng', 'env_rng')}
torch.save(keep, '$S/policy.pt')"
s2r eval --checkpoint $R/student-ship --episodes $EPISODES --randomization wtw --json \
  --out $S/eval_wtw.json --plot $S/fig3.png > /dev/null
s2r bench policy --onnx $S.onnx --checkpoint $R/student-ship/checkpoint.pt --json \
  > $S/bench_policy.json
# deploy: mock, udp against the fake robot on loopback, can against the fake motor bus
s2r deploy --robot go1 --backend mock --policy $S.onnx --duration 8 --trigger-after 2 \
  --log $R/deploy-mock | tee $S/deploy_mock.txt
s2r fake-robot --protocol udp --port 8017 -o friction=0.8 --duration 60 > $R/fake-udp.log 2>&1 &
FAKE=$!
sleep 3
s2r deploy --robot go1 --backend udp --policy $S.onnx --duration 8 --trigger-after 2 \
  -o robot_ip=127.0.0.1 -o robot_port=8017 -o local_port=0 --log $R/deploy-udp \
  | tee $S/deploy_udp.txt
kill -TERM $FAKE; wait $FAKE || true
cat $R/fake-udp.log >> $S/deploy_udp.txt
python scripts/deploy_can_fake.py -o friction=0.8 -- --policy $S.onnx --duration 8 \
  --trigger-after 2 --log $R/deploy-can | tee $S/deploy_can.txt
# replay comparisons (Fig. 4 style), nominal and perturbed sim
for b in mock udp can; do
  s2r compare --log $R/deploy-$b --out $S/compare-$b > $S/compare-$b.txt
done
s2r compare --log $R/deploy-mock --out $S/compare-mock-perturbed \
  --randomization motor_strength=0.85,friction=0.3 > $S/compare-mock-perturbed.txt
echo ship done
