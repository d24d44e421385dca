"""`s2r compare`: a deployment log against its simulation (Fig. 4), on deterministic mock logs.

The logs are written through hardware.log's writer from a lockstep mock rollout that follows
the deploy loop's protocol (stand, policy with the trigger one-hot and a one-tick inference
delay, damping): the loop itself runs in real time with a policy thread, so it is used once
(the last test) only for what does not depend on its timing.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hardware_testutil import write_test_policy

from hardware.log import DeployLogWriter, policy_columns, tick_columns
from hardware.mock import MockConfig, MockDriver
from hardware.observation import ObservationBuilder, trigger_command
from hardware.onnx_policy import OnnxPolicy
from hardware.safety import SafetyState
from hardware.types import JointCommand
from s2r.compare import (
    CompareError,
    RunInfo,
    Trace,
    compare,
    compare_cmd,
    derive_stages,
    euler,
    xcorr_lag,
)
from s2r.robots import GO1
from s2r.tasks import get_task

DT = 0.002
NOMINAL = {"motor_strength": 1.0, "added_mass": 0.0}  # friction 0.8 = the Menagerie feet's
PERTURBED = {"motor_strength": 0.85, "friction": 0.3, "added_mass": 0.0}


def rollout(
    d: Path, policy: str, seconds: float = 1.6, trigger_after: float = 0.6, stand_s: float = 0.3,
    settle_s: float = 0.0, truth: bool = True, backend: str = "mock", real: bool = False,
    **opts,
) -> Path:  # fmt: skip
    """A deploy log of the mock Go1: stand (PD to the default pose), the policy, damping.
    `settle_s` of standing happen before the log starts (a robot already on its feet)."""
    cfg = MockConfig(**{**NOMINAL, **opts})
    drv = MockDriver(GO1, cfg)
    drv.connect()
    pol = OnnxPolicy(policy, "go1")
    c = pol.contract
    ob = ObservationBuilder(c)
    dec = int(round(c.control_dt / DT))
    q0, kp, kd = (np.asarray(x, dtype=np.float64) for x in (c.default_q, c.kp, c.kd))
    stand = JointCommand.position(q0, 20.0, 0.5)
    for _ in range(int(round(settle_s / DT))):
        drv.read()
        drv.send(stand)
    meta = {
        "robot": "go1", "task": c.task, "joint_names": list(GO1.joint_names),
        "backend": {"name": backend, "config": asdict(cfg) if backend == "mock" else {},
                    "real": real},
        "policy": {"path": policy, "contract": asdict(c)},
        "rates": {"driver_hz": 1 / DT, "policy_hz": 1 / c.control_dt, "decimation": dec},
        "safety_states": {s.name: int(s) for s in SafetyState}, "trigger": None,
    }  # fmt: skip
    w = DeployLogWriter(d, meta, tick_columns(12, 4, truth), policy_columns(c.obs_dim, 12))
    k0 = int(round(stand_s / DT))
    k_end = k0 + int(round(seconds / DT))
    k_trig = k0 + int(round(trigger_after / DT))
    ema, last, pending = q0.copy(), np.zeros(12), None
    for k in range(k_end + 50):
        s = drv.read()
        if k < k0:
            state, cmd = SafetyState.STANDING, stand
        elif k < k_end:
            state = SafetyState.POLICY
            if k == k0:
                ema, last, pending = s.q.copy(), np.zeros(12), None
                ob.reset()
                pol.reset()
            if k == k_trig:
                w.update_meta(trigger={"tick": k, "t": k * DT, "policy_t": (k - k0) * DT})
            if pending is not None:  # the action of the last inference, one tick later
                last = np.clip(pending, -10, 10)
                ema = c.ema * (q0 + c.action_scale * last) + (1 - c.ema) * ema
                pending = None
            if (k - k0) % dec == 0:
                cmd_in = trigger_command(None if k < k_trig else (k - k_trig) * DT)
                obs = ob.push(ob.frame(s.quat, s.q, s.dq, last, cmd_in))
                pending = pol.act(obs).astype(np.float64)
                w.policy_row([k * DT, k, obs, pending, cmd_in, 150.0])
            q = np.clip(ema, GO1.hard_q_min, GO1.hard_q_max)
            cmd = JointCommand.position(q, kp, kd)
        else:
            state, cmd = SafetyState.DONE, JointCommand.damping(12, 3.0)
        drv.send(cmd)
        row = [k * DT, k, int(state), 0, 1, s.q, s.dq, s.tau_est, s.quat, s.gyro, s.acc,
               s.foot_force, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau_ff]  # fmt: skip
        if truth:
            row += [s.extra["base_pos"], s.extra["base_quat"]]
        w.tick_row(row)
    w.close(end={"reason": "duration"})
    return d


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """name -> log dir: nominal and perturbed mock runs of one policy."""
    d = tmp_path_factory.mktemp("compare")
    pol = write_test_policy(d / "policy.onnx", scale=0.5, seed=3)
    return {
        "policy": Path(pol),
        "nominal": rollout(d / "nominal", pol),
        "perturbed": rollout(d / "perturbed", pol, **PERTURBED),
    }


def _errs(s: dict) -> dict[str, float]:
    r = s["rmse"]
    return {k: r[k] for k in ("q_mean", "dq_mean", "roll", "pitch", "yaw")}


@pytest.mark.parametrize("mode", ["open-loop", "closed-loop"])
def test_perturbed_dynamics_give_larger_errors(logs, mode) -> None:
    nom = compare(logs["nominal"], mode=mode, figures=False).summary
    per = compare(logs["perturbed"], mode=mode, figures=False).summary
    en, ep = _errs(nom), _errs(per)
    print(f"\n{mode} RMSE nominal   {en}\n{mode} RMSE perturbed {ep}")
    assert en["q_mean"] < 1e-4 and en["dq_mean"] < 1e-3 and en["pitch"] < 1e-4
    assert ep["q_mean"] > 0.01 and ep["q_mean"] > 100 * en["q_mean"]
    assert ep["dq_mean"] > 10 * en["dq_mean"] and ep["pitch"] > 10 * en["pitch"]
    assert ep["roll"] > en["roll"] and ep["yaw"] > en["yaw"]
    assert nom["warnings"] == [] and not nom["truncated"]
    assert nom["time"]["samples"] == 800 and nom["time"]["zero"] == "trigger"
    assert nom["time"]["from_s"] == pytest.approx(-0.6) and nom["alignment"]["shift_s"] == 0.0
    assert nom["initial_state"]["base_height_from"] == "base_pos"


def test_log_physics_reproduces_the_perturbed_run(logs) -> None:
    """The simulation's motor strength and friction are the mock's: with the log's own physics
    the perturbed run is reproduced, in both modes (closed loop: same policy, same timing)."""
    for mode in ("open-loop", "closed-loop"):
        s = compare(logs["perturbed"], mode=mode, randomization="log", figures=False).summary
        assert s["physics"]["motor_strength"] == 0.85 and s["physics"]["friction"] == 0.3
        assert s["rmse"]["q_mean"] < 1e-4 and s["rmse"]["pitch"] < 1e-4, (mode, s["rmse"])
    s = compare(logs["perturbed"], randomization="motor_strength=0.85,friction=0.3",
                figures=False).summary  # fmt: skip
    assert s["rmse"]["q_mean"] < 1e-4
    with pytest.raises(CompareError, match="unknown"):
        compare(logs["perturbed"], randomization="gravity=3", figures=False)


def test_outputs_figures_json_report_and_cli(logs, tmp_path) -> None:
    out = tmp_path / "out"
    r = CliRunner().invoke(compare_cmd, ["--log", str(logs["perturbed"]), "--out", str(out),
                                         "--mode", "closed-loop", "--legs", "all"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "RMSE q" in r.output and "success: log False, sim False" in r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["figures"] == [f"compare_{leg}.png" for leg in ("FR", "FL", "RR", "RL")]
    for f in s["figures"]:
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(s["rmse"]["q"]) == set(GO1.joint_names)
    assert s["stages"]["log"]["stand"] == pytest.approx(-0.6)
    assert s["success"]["rule"].startswith("((turn >=")
    md = (out / "report.md").read_text()
    assert "![compare_FL.png](compare_FL.png)" in md and "| FL_thigh_joint |" in md
    assert np.load(out / "sim_trace.npz")["q"].shape == (1000, 12)
    r = CliRunner().invoke(compare_cmd, ["--log", str(logs["nominal"]), "--out", str(out),
                                         "--legs", "XX"])  # fmt: skip
    assert r.exit_code != 0 and "unknown leg" in r.output


def test_real_go1_format_log(logs, tmp_path) -> None:
    """A real robot's log (udp, no base_pos, wall-clock ticks) of a robot already standing:
    placed on the floor by its lowest point, stages from the kinematic height."""
    d = rollout(tmp_path / "real", str(logs["policy"]), settle_s=0.4, truth=False,
                backend="udp", real=True)  # fmt: skip
    truth = rollout(tmp_path / "truth", str(logs["policy"]), settle_s=0.4)
    s = compare(d, mode="closed-loop", figures=False).summary
    st = compare(truth, mode="closed-loop", figures=False).summary
    assert s["backend"] == "udp" and not s["time"]["lockstep"]
    assert s["initial_state"]["base_height_from"] == "at rest on the floor"
    assert s["initial_state"]["base_height"] == pytest.approx(
        st["initial_state"]["base_height"], abs=2e-3)  # fmt: skip
    assert s["stages"]["height_from"].startswith("kinematic")
    assert s["rmse"]["q_mean"] < 0.01 and s["rmse"]["pitch"] < 0.01
    s = compare(d, randomization="log", figures=False).summary  # no simulated physics: nominal
    assert "no simulated physics" in s["warnings"][0]


def _truncate(src: Path, dst: Path, frac: float) -> None:
    dst.mkdir()
    meta = json.loads((src / "meta.json").read_text())
    meta["complete"] = False
    (dst / "meta.json").write_text(json.dumps(meta))
    text = (src / "ticks.csv").read_text()
    (dst / "ticks.csv").write_text(text[: int(len(text) * frac)])  # ends mid-line


def test_truncated_log_without_policy_csv(logs, tmp_path) -> None:
    d = tmp_path / "crash"
    _truncate(logs["perturbed"], d, 0.6)
    for mode in ("open-loop", "closed-loop"):
        s = compare(d, tmp_path / f"out-{mode}", mode=mode).summary
        w = " | ".join(s["warnings"])
        assert s["truncated"] and "incomplete last line" in w and "policy.csv is missing" in w
        assert "did not finish" in w and "compared up to t =" in w
        assert 0 < s["time"]["samples"] < 800 and s["rmse"]["q_mean"] > 0.01
    full = compare(logs["perturbed"], mode="closed-loop", randomization="log").summary
    cut = compare(d, mode="closed-loop", randomization="log", figures=False).summary
    assert full["rmse"]["q_mean"] < 1e-4 and cut["rmse"]["q_mean"] < 1e-4  # delay fallback
    r = CliRunner().invoke(compare_cmd, ["--log", str(d), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0 and "warning: ticks.csv: incomplete last line" in r.output


def test_corrupt_logs_clear_messages(logs, tmp_path) -> None:
    bad = tmp_path / "bad"
    _truncate(logs["nominal"], bad, 0.5)
    lines = (bad / "ticks.csv").read_text().split("\n")
    lines[300] = "1.0,2.0,garbage"
    (bad / "ticks.csv").write_text("\n".join(lines[:-1]) + "\n")
    s = compare(bad, figures=False).summary
    assert any("malformed row 300" in w for w in s["warnings"]) and s["time"]["samples"] > 0
    (bad / "meta.json").write_text('{"format": "s2r-deploy-log", "vers')  # cut mid-write
    s = compare(bad, figures=False).summary
    assert "meta.json is corrupt" in s["warnings"][0] and "assumed meta" in s["warnings"][0]
    assert s["task"] is None and s["time"]["window"] == "policy" and s["time"]["samples"] > 0
    (bad / "ticks.csv").write_text("")
    with pytest.raises(CompareError, match="0 readable tick row"):
        compare(bad, figures=False)
    r = CliRunner().invoke(compare_cmd, ["--log", str(tmp_path / "none"), "--out", "x"])
    assert r.exit_code == 1 and "is not a directory" in r.output
    with pytest.raises(CompareError, match="neither is a file"):
        empty = tmp_path / "np"
        _truncate(logs["nominal"], empty, 1.0)
        meta = json.loads((empty / "meta.json").read_text())
        meta["policy"]["path"] = str(tmp_path / "gone.onnx")
        (empty / "meta.json").write_text(json.dumps(meta))
        compare(empty, mode="closed-loop", figures=False)


def _flip_trace(final_turn: float) -> tuple[RunInfo, Trace, np.ndarray]:
    """A scripted back-flip: stand, trigger at 0.5 s, crouch, jump at 1.0 s, turn about -y
    by `final_turn` in the air, land at 1.5 s, stand until 2.5 s."""
    n = 1250
    t = np.arange(n) * DT
    theta = -final_turn * np.clip((t - 1.0) / 0.5, 0, 1)
    gyro = np.zeros((n, 3))
    gyro[:, 1] = np.gradient(theta, DT)
    quat = np.stack([np.cos(theta / 2), 0 * t, np.sin(theta / 2), 0 * t], axis=1)
    height = np.interp(t, [0, 0.5, 0.8, 1.0, 1.25, 1.5, 2.5], [0.32, 0.32, 0.22, 0.3, 0.5,
                                                               0.3, 0.32])  # fmt: skip
    ff = np.where(((t >= 1.0) & (t < 1.5))[:, None], 0.0, 40.0) * np.ones((1, 4))
    q = np.tile(GO1.default_q, (n, 1))
    tr = Trace(q, 0 * q, 0 * q, quat, gyro, ff, None)
    info = RunInfo(DT, t, np.arange(n), 0, np.ones(n, dtype=bool), 0, 250, np.ones(n, int),
                   True)  # fmt: skip
    return info, tr, height


def test_stage_rules_find_a_full_flip_and_refuse_a_half_one() -> None:
    task = get_task("go1-backflip")
    info, tr, h = _flip_trace(2 * math.pi)
    st = derive_stages(task, GO1, info, tr, h, "base_pos", 10.0, 10)
    e = st.entries
    assert list(e) == ["stand", "sit", "jump", "air", "land"]
    assert e["stand"] == 0 and e["sit"] == pytest.approx(0.52, abs=0.021)
    assert e["jump"] == pytest.approx(0.74, abs=0.03) and e["air"] == pytest.approx(1.0, abs=0.02)
    assert e["land"] == pytest.approx(1.5, abs=0.02)
    assert st.success and st.failed_at is None and st.turn == pytest.approx(2 * math.pi, 0.03)
    info, tr, h = _flip_trace(0.9 * math.pi)  # lands on its back
    st = derive_stages(task, GO1, info, tr, h, "base_pos", 10.0, 10)
    assert not st.success and st.failed_at == pytest.approx(1.5, abs=0.02)
    assert st.entries["land"] is None


def test_backflip_pitch_is_continuous_and_yaw_unwrapped() -> None:
    th = np.linspace(0, -2 * math.pi, 400)
    quat = np.stack([np.cos(th / 2), 0 * th, np.sin(th / 2), 0 * th], axis=1)
    rpy = euler(quat, turn_axis=1)
    np.testing.assert_allclose(rpy[:, 1], th, atol=1e-9)
    np.testing.assert_allclose(rpy[:, [0, 2]], 0, atol=1e-9)
    ps = np.linspace(0, 3 * math.pi, 400)  # yaw past +-pi: unwrapped
    quat = np.stack([np.cos(ps / 2), 0 * ps, 0 * ps, np.sin(ps / 2)], axis=1)
    np.testing.assert_allclose(euler(quat, 1)[:, 2], ps, atol=1e-9)
    np.testing.assert_allclose(euler(quat, 0)[:, 2], ps, atol=1e-9)


def test_xcorr_finds_a_shift() -> None:
    t = np.arange(1000) * DT
    x = np.sin(2 * np.pi * 1.3 * t) * np.exp(-((t - 1) ** 2))
    assert xcorr_lag(x, np.roll(x, 17), 100)[0] == 17
    assert xcorr_lag(x, np.roll(x, -40), 100)[0] == -40
    assert xcorr_lag(np.zeros(1000), x, 100)[0] is None
    assert xcorr_lag(t, 1.2 * t, 100)[0] is None  # a drift: no peak inside the window


def test_scripted_flip_log_success_differs_from_simulation(tmp_path) -> None:
    """A log of a (scripted) full back-flip: the log succeeds, the replay of its damping
    commands in simulation does not; both appear in the summary and the report."""
    info, tr, h = _flip_trace(2 * math.pi)
    c = OnnxPolicy(write_test_policy(tmp_path / "p.onnx"), "go1").contract
    meta = {"robot": "go1", "task": "go1-backflip", "backend": {"name": "mock", "real": False},
            "policy": {"path": None, "contract": asdict(c)}, "rates": {"driver_hz": 500.0},
            "trigger": {"tick": 250}}  # fmt: skip
    w = DeployLogWriter(tmp_path / "flip", meta, tick_columns(12, 4, True), policy_columns(420, 12))
    damp = JointCommand.damping(12, 3.0)
    for i in range(len(info.t)):
        pos = [0.0, 0.0, h[i]]
        w.tick_row([info.t[i], i, 3, 0, 1, tr.q[i], tr.dq[i], tr.tau[i], tr.quat[i], tr.gyro[i],
                    np.zeros(3), tr.foot_force[i], damp.q, damp.dq, damp.kp, damp.kd,
                    damp.tau_ff, pos, tr.quat[i]])  # fmt: skip
    w.close()
    s = compare(tmp_path / "flip", tmp_path / "out").summary
    assert s["success"]["log"]["success"] and not s["success"]["sim"]["success"]
    assert not s["success"]["same"] and s["success"]["log"]["last_stage"] == "land"
    assert s["stages"]["log"]["air"] == pytest.approx(0.5, abs=0.02)  # t = 0 at the trigger
    assert s["rmse"]["pitch"] > 1.0  # the simulation does not turn
    assert "log **True**" in (tmp_path / "out" / "report.md").read_text()


def test_compare_imports_no_torch(logs) -> None:
    code = (
        "import sys; from s2r.compare import compare;"
        f"compare({str(logs['nominal'])!r}, mode='closed-loop', figures=False);"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'teacher', 'student')];"
        "assert not bad, bad; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


def test_s2r_cli_has_compare() -> None:
    from s2r.cli import main

    assert main.commands["compare"] is compare_cmd


def test_log_of_the_real_deploy_loop(logs, tmp_path) -> None:
    """`s2r deploy --backend mock` (real time, policy thread): with the log's physics the
    simulation reproduces it in both modes (closed loop: delays read from the log)."""
    from hardware.cli import main

    d = tmp_path / "deploy"
    r = CliRunner().invoke(main, ["deploy", "--backend", "mock", "--policy", str(logs["policy"]),
                                  "--duration", "1", "--trigger-after", "0.5", "--log", str(d),
                                  "--settle-s", "0.1", "--exit-damping-s", "0.1",
                                  "--policy-timeout", "0.5"])  # fmt: skip
    assert r.exit_code == 0, r.output
    for mode in ("open-loop", "closed-loop"):
        s = compare(d, mode=mode, randomization="log", figures=False).summary
        assert s["time"]["samples"] == 500 and s["rmse"]["q_mean"] < 1e-4, (mode, s["rmse"])
