"""Fault tests on the mock robot: each measures the time from the fault to damping."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from hardware_testutil import PyPolicy

from hardware.driver import make_driver
from hardware.log import read_log
from hardware.loop import ControlLoop, LoopConfig
from hardware.safety import Fault, SafeDriver, SafetyConfig, SafetyState
from s2r.robots import GO1

FAULT_T = 0.3  # robot time of the fault: the policy runs from about 0.16 s


def run(tmp_path, faults=(), policy=None, duration=0.5, **safety):
    d = make_driver("mock", GO1, faults=tuple(faults))
    scfg = SafetyConfig(standup_ticks=50, **safety)
    safe = SafeDriver(d, GO1, scfg)
    lcfg = LoopConfig(
        duration=duration, damping_s=0.02, settle_s=0.04, exit_damping_s=0.05, trigger_after=None
    )
    loop = ControlLoop(safe, policy or PyPolicy(), GO1, lcfg, log_dir=str(tmp_path / "log"))
    return loop.run(), d, read_log(tmp_path / "log")


def damped_after_trip(log) -> None:
    """Once tripped, every command in the log is damping (Kp 0, q* PosStopF)."""
    tripped = log.ticks["safety_state"] >= SafetyState.FAULT
    assert tripped.any()
    first = int(np.flatnonzero(tripped)[0])
    assert (log.ticks["kp"][first:] == 0).all()
    assert (log.ticks["q_des"][first:] > 1e9).all()
    assert log.ticks["safety_state"][first - 1] == SafetyState.POLICY


def report(name: str, seconds: float) -> None:
    print(f"\ntime to damping [{name}]: {1e3 * seconds:.2f} ms")


def test_state_stops(tmp_path) -> None:
    res, d, log = run(tmp_path, [f"stop@{FAULT_T}"])
    assert res.reason == "fault" and res.faults & Fault.STALE_STATE
    dt = res.t_damping - d.faults.onsets["stop"]
    report("state stops", dt)
    assert 0.006 <= dt <= 0.020  # timeout 10 ms after the last good state, 1 tick before
    damped_after_trip(log)


def test_policy_returns_nan(tmp_path) -> None:
    p = PyPolicy(nan_at=10)
    res, _, log = run(tmp_path, policy=p)
    assert res.reason == "fault" and res.faults & Fault.NONFINITE_COMMAND
    dt = res.t_damping - p.t_nan
    report("policy NaN", dt)
    assert dt <= 0.004  # the next tick at the latest
    damped_after_trip(log)


def test_policy_late(tmp_path) -> None:
    p = PyPolicy(slow_at=10, sleep_s=0.3)
    res, _, log = run(tmp_path, policy=p)
    assert res.reason == "fault" and res.faults & Fault.POLICY_LATE
    dt = res.t_damping - p.t_slow
    report("policy late (40 ms timeout)", dt)
    assert 0.040 <= dt <= 0.046
    damped_after_trip(log)


def test_estop_button(tmp_path) -> None:
    res, d, log = run(tmp_path, [f"button@{FAULT_T}=B"])
    assert res.reason == "estop" and res.faults & Fault.ESTOP_BUTTON and res.exit_code == 0
    dt = res.t_damping - d.faults.onsets["button"]
    report("e-stop button", dt)
    assert dt <= 0.002
    tripped = log.ticks["safety_state"] == SafetyState.ESTOP
    assert (log.ticks["kp"][tripped] == 0).all()


def test_estop_sigterm(tmp_path) -> None:
    sent = {}

    def kill() -> None:
        sent["t"] = time.perf_counter()
        os.kill(os.getpid(), signal.SIGTERM)

    timer = threading.Timer(0.35, kill)
    timer.start()
    try:
        res, _, log = run(tmp_path, duration=5.0)
    finally:
        timer.cancel()
    assert res.reason == "estop" and res.faults & Fault.ESTOP_SIGNAL
    dt = res.t_damping - sent["t"]
    report("SIGTERM", dt)
    assert dt <= 0.004
    assert not log.truncated and log.meta["end"]["reason"] == "estop"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def test_joint_beyond_limit(tmp_path) -> None:
    res, d, log = run(tmp_path, [f"joint@{FAULT_T}=5"])
    assert res.reason == "fault" and res.faults & Fault.JOINT_LIMIT
    dt = res.t_damping - d.faults.onsets["joint"]
    report("joint beyond limit", dt)
    assert dt <= 0.002
    damped_after_trip(log)


@pytest.mark.parametrize("ticks", [5, 6])
def test_power_over_limit(tmp_path, ticks: int) -> None:
    res, d, log = run(tmp_path, [f"power@{FAULT_T}+{ticks * 0.002}=3000"], power_limit=2000.0)
    if ticks == 5:  # tolerated, like the SDK's PowerProtect
        assert res.reason == "duration" and res.faults == 0
        return
    assert res.reason == "fault" and res.faults & Fault.POWER
    dt = res.t_damping - d.faults.onsets["power"]
    report("power over limit for 6 ticks", dt)
    assert 0.009 <= dt <= 0.014  # 5 tick periods after the first hot reading
    damped_after_trip(log)
    first = int(np.flatnonzero(log.ticks["faults"])[0])
    assert log.ticks["tick"][first] - d.faults.onset_ticks["power"] == 5


def test_remote_trigger_button_starts_the_airborne_window(tmp_path) -> None:
    d = make_driver("mock", GO1, faults=(f"button@{FAULT_T}=A",))
    safe = SafeDriver(d, GO1, SafetyConfig(standup_ticks=50))
    lcfg = LoopConfig(
        duration=0.4, damping_s=0.02, settle_s=0.04, exit_damping_s=0.02, trigger_after=None
    )
    res = ControlLoop(safe, PyPolicy(), GO1, lcfg, log_dir=str(tmp_path / "log")).run()
    log = read_log(tmp_path / "log")
    assert res.reason == "duration"
    onset = d.faults.onset_ticks["button"]
    assert res.trigger_tick is not None and log.meta["trigger"]["tick"] == res.trigger_tick
    row = int(np.flatnonzero(log.ticks["tick"] == res.trigger_tick)[0])
    assert log.ticks["tick"][row] - onset <= 1  # the tick its reading arrived
    assert safe.suspend_until > 1.4 + d.faults.onsets["button"]  # go1-backflip: 1.5 s
    P = log.policy
    assert (P["command"][P["tick"] < res.trigger_tick] == [1, 0, 0]).all()
    assert (P["command"][P["tick"] >= res.trigger_tick][:10] == [0, 1, 0]).all()
