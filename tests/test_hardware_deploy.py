"""`s2r deploy` on the mock backend: runs out of the box, prints loop timing, logs it all."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from click.testing import CliRunner
from hardware_testutil import write_test_policy

from hardware.cli import DEFAULT_POLICY, main
from hardware.log import read_log
from hardware.safety import SafetyState
from s2r.robots import GO1


def _json(output: str) -> dict:
    return json.loads(output.strip().splitlines()[-1])


def test_mock_deploy_timing_and_log(tmp_path) -> None:
    pol = write_test_policy(tmp_path / "p.onnx", scale=0.3)
    d = tmp_path / "log"
    r = CliRunner().invoke(
        main,
        [
            "deploy",
            "--backend",
            "mock",
            "--policy",
            pol,
            "--duration",
            "2",
            "--log",
            str(d),
            "--trigger-after",
            "1.0",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    print("\n" + r.output)
    assert "jitter p50" in r.output and "overruns 0" in r.output
    res = _json(r.output)
    t = res["timing"]
    assert res["reason"] == "duration"
    assert t["jitter_p99_us"] <= 1000.0 and t["policy_overruns"] == 0
    log = read_log(d)
    assert not log.truncated and log.meta["backend"]["name"] == "mock"
    assert log.meta["policy"]["contract"]["obs_dim"] == 420
    states = log.ticks["safety_state"]
    pol_rows = np.flatnonzero(states == SafetyState.POLICY)
    assert len(pol_rows) == 1000 and (np.diff(pol_rows) == 1).all()
    # stand-up before the policy, damping at the end
    assert (states[: pol_rows[0]] <= SafetyState.STANDING).all()
    assert (states[pol_rows[-1] + 1 :] == SafetyState.DONE).all()
    P = log.policy
    assert 99 <= len(P["t"]) <= 101 and (np.diff(P["tick"]) == 10).all()
    # trigger one-hot 1 s after the policy start; the first observation repeats its frame
    trig = log.meta["trigger"]["tick"]
    assert trig == pol_rows[0] + 500
    cmd = P["command"]
    assert (cmd[P["tick"] < trig] == [1, 0, 0]).all()
    assert (cmd[(P["tick"] >= trig) & (P["tick"] < trig + 100)] == [0, 1, 0]).all()
    assert (cmd[P["tick"] >= trig + 100] == [0, 0, 1]).all()
    obs0 = P["obs"][0].reshape(10, 42)
    assert np.allclose(obs0, obs0[0])
    assert np.allclose(P["obs"][1, 42 + 27 : 42 + 39], 0)  # last_action of t-1 is zero
    np.testing.assert_allclose(P["obs"][2, 27:39], P["action"][1], rtol=1e-5, atol=1e-6)
    # EMA target from the action, sent with the contract's gains at the next ticks
    T = log.ticks
    q0 = np.asarray(GO1.default_q)
    for i in (3, 40):
        k = int(P["tick"][i])
        row = np.flatnonzero(T["tick"] == k)[0]
        prev, nxt = T["q_des"][row], T["q_des"][row + 2]
        want = 0.5 * (q0 + 0.25 * P["action"][i]) + 0.5 * prev
        np.testing.assert_allclose(nxt, np.clip(want, GO1.hard_q_min, GO1.hard_q_max), atol=1e-5)
    assert (T["kp"][pol_rows] == 20).all() and (T["kd"][pol_rows] == 0.5).all()
    assert np.isfinite(T["base_pos"]).all() and T["base_pos"][pol_rows, 2].min() > 0.15


def test_default_policy_path_and_clear_error(tmp_path) -> None:
    assert DEFAULT_POLICY == "exported/go1-backflip-student.onnx"
    r = CliRunner().invoke(main, ["deploy", "--policy", str(tmp_path / "none.onnx")])
    assert r.exit_code != 0 and "not found" in r.output


def test_deploy_path_imports_no_torch() -> None:
    code = (
        "import sys, hardware.cli, hardware.loop, hardware.udp, hardware.canbus, hardware.policy,"
        " hardware.onnx_policy, hardware.log, hardware.safety, hardware.driver as d;"
        "from s2r.robots import GO1; d.make_driver('udp', GO1); d.make_driver('can', GO1);"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'teacher', 'student')];"
        "assert not bad, bad; assert 'hardware.sim' not in sys.modules; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr
