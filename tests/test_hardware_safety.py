"""The safety layer on a scripted driver (no physics): state machine, clamps and guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.driver import Driver, DriverError
from hardware.safety import Fault, SafeDriver, SafetyConfig, SafetyState, roll_pitch
from hardware.types import POS_STOP_F, JointCommand, RobotState, button_mask
from s2r.robots import GO1

Q0 = np.asarray(GO1.default_q)


def state(q=None, **kw) -> RobotState:
    base = dict(
        q=Q0.copy() if q is None else np.asarray(q, float),
        dq=np.zeros(12),
        tau_est=np.zeros(12),
        quat=np.array([1.0, 0, 0, 0]),
        gyro=np.zeros(3),
        acc=np.array([0, 0, 9.81]),
        foot_force=np.zeros(4),
    )
    base.update(kw)
    return RobotState(**base)


class ScriptDriver(Driver):
    name = "script"

    def __init__(self, real: bool = False):
        super().__init__(GO1, None)
        self.next: RobotState | None = state()
        self.sent: list[JointCommand] = []
        self.real = real

    @property
    def is_real(self) -> bool:
        return self.real

    def connect(self) -> None:
        pass

    def read(self) -> RobotState | None:
        return self.next

    def send(self, cmd: JointCommand) -> None:
        self.sent.append(cmd)

    def close(self) -> None:
        pass


def make(cfg: SafetyConfig | None = None) -> tuple[SafeDriver, ScriptDriver]:
    d = ScriptDriver()
    s = SafeDriver(d, GO1, cfg or SafetyConfig())
    s.connect()
    return s, d


def to_policy(s: SafeDriver) -> None:
    s.read()
    assert s.request_standup()
    for _ in range(s.cfg.standup_ticks + 5):
        s.read()
        s.send()
    assert s.state == SafetyState.STANDING and s.request_policy()


def test_starts_in_damping_and_damping_command() -> None:
    s, d = make()
    s.read()
    cmd = s.send(JointCommand.position(Q0, 20, 0.5))  # a desired command is ignored
    assert s.state == SafetyState.DAMPING and cmd.is_damping()
    assert (cmd.mode == 0x0A).all() and (cmd.kp == 0).all() and (cmd.q == POS_STOP_F).all()
    assert (cmd.kd == 3.0).all() and (cmd.dq == 0).all()
    assert not s.request_policy()  # never from damping


def test_standup_ramp_bounded_and_reaches_default() -> None:
    s, d = make(SafetyConfig(standup_ticks=200))
    lying = np.array([0.0, 1.1, -2.7] * 4)
    d.next = state(lying)
    s.read()
    s.request_standup()
    qs = [lying]
    while s.state == SafetyState.STANDUP:
        s.read()
        qs.append(s.send().q)
    steps = np.abs(np.diff(np.array(qs), axis=0))
    assert steps.max() <= 0.05 + 1e-12
    assert len(qs) - 1 == 200 and np.allclose(qs[-1], Q0)
    assert (d.sent[-1].kp == 20).all()


def test_standup_step_bound_with_few_ticks() -> None:
    s, d = make(SafetyConfig(standup_ticks=5))
    d.next = state(np.array([0.0, 1.1, -2.7] * 4))
    s.read()
    s.request_standup()
    prev = d.next.q
    n = 0
    while s.state == SafetyState.STANDUP:
        q = s.send().q
        assert np.abs(q - prev).max() <= 0.05 + 1e-12
        prev, n = q, n + 1
    assert n > 5  # the 0.05 rad/tick bound stretched the ramp


def test_clamps_on_every_policy_command() -> None:
    s, d = make(SafetyConfig(standup_ticks=10))
    to_policy(s)
    hi = np.asarray(GO1.hard_q_max)
    want = JointCommand.position(hi + 1.0, 500.0, 50.0)
    want.tau_ff[:] = 100.0
    cmd = s.send(want)
    assert (cmd.q <= hi + 1e-12).all() and (cmd.kp <= s.cfg.kp_max).all()
    assert (cmd.kd <= s.cfg.kd_max).all() and (cmd.tau_ff <= 33.5).all()
    # the position term alone cannot ask for more than the torque limit
    assert (np.abs(cmd.kp * (cmd.q - d.next.q)) <= 33.5 + 1e-9).all()


def test_power_protect_6_ticks_trips_5_does_not() -> None:
    s, d = make(SafetyConfig(standup_ticks=10, power_limit=1000.0))
    to_policy(s)
    hot = state(tau_est=np.full(12, 10.0), dq=np.full(12, 10.0))  # 1200 W
    for _ in range(5):
        d.next = hot
        s.read()
    assert s.state == SafetyState.POLICY
    d.next = state()
    s.read()
    for i in range(6):
        d.next = hot
        s.read()
        assert (s.state == SafetyState.FAULT) == (i == 5)
    assert s.faults & Fault.POWER and s.send().is_damping()


def test_nan_state_and_nan_command() -> None:
    s, d = make(SafetyConfig(standup_ticks=10))
    to_policy(s)
    d.next = state(q=np.r_[np.nan, Q0[1:]])
    s.read()
    assert s.faults & Fault.NONFINITE_STATE and s.send().is_damping()
    s, d = make(SafetyConfig(standup_ticks=10))
    to_policy(s)
    s.read()
    assert s.send(JointCommand.position(np.full(12, np.inf), 20, 0.5)).is_damping()
    assert s.faults & Fault.NONFINITE_COMMAND


def test_joint_limit_and_stale_state() -> None:
    s, d = make(SafetyConfig(standup_ticks=10))
    to_policy(s)
    q = Q0.copy()
    q[4] = GO1.hard_q_max[4] + 0.2
    d.next = state(q)
    s.read()
    assert s.faults & Fault.JOINT_LIMIT and "FL_thigh" in s.reason
    s, d = make(SafetyConfig(standup_ticks=10, state_timeout=0.01))
    to_policy(s)
    t = s.t_fresh
    d.next = None
    s.read(t + 0.009)
    assert s.state == SafetyState.POLICY
    s.read(t + 0.011)
    assert s.faults & Fault.STALE_STATE and s.send().is_damping()


def test_orientation_guard_is_suspended_in_the_window() -> None:
    flipped = np.array([math.cos(1.0), 0.0, math.sin(1.0), 0.0])  # pitch 2 rad about y
    assert max(abs(a) for a in roll_pitch(flipped)) > 1.6
    s, d = make(SafetyConfig(standup_ticks=10))
    to_policy(s)
    t = s.t_fresh
    s.suspend_orientation(t + 1.0)
    d.next = state(quat=flipped)
    s.read(t + 0.5)
    s.read(t + 0.999)
    assert s.state == SafetyState.POLICY
    s.read(t + 1.001)
    assert s.faults & Fault.ORIENTATION


def test_estop_button_and_latching() -> None:
    s, d = make(SafetyConfig(standup_ticks=10, estop_buttons="L2+B"))
    to_policy(s)
    d.next = state(buttons=button_mask(("B",)))
    s.read()
    assert s.state == SafetyState.POLICY  # B alone is not L2+B
    d.next = state(buttons=button_mask(("L2", "B")))
    s.read()
    assert s.state == SafetyState.ESTOP and s.send().is_damping()
    d.next = state()
    s.read()
    assert not s.request_standup() and s.send().is_damping()  # latched


def test_real_robot_needs_the_flag() -> None:
    with pytest.raises(DriverError, match="i-am-next-to-a-real-robot"):
        SafeDriver(ScriptDriver(real=True), GO1)
    SafeDriver(ScriptDriver(real=True), GO1, allow_real=True)


def test_airborne_window_relaxes_target_clamp_power_and_joint_margin_only_inside() -> None:
    import time

    cfg = SafetyConfig(standup_ticks=10, power_limit=1000.0, airborne_power_limit=5000.0)
    s, d = make(cfg)
    to_policy(s)
    hi = np.asarray(GO1.hard_q_max)
    past = JointCommand.position(hi + 0.5, 20.0, 0.5)
    assert (s.send(past).q <= hi + 1e-12).all()  # outside the window: the hard limits
    s.suspend_orientation(time.perf_counter() + 60.0)
    cmd = s.send(past)  # inside: up to the airborne margin (the motors bound the torque)
    assert np.allclose(cmd.q, hi + 0.5)
    far = JointCommand.position(hi + 5.0, 20.0, 0.5)
    assert np.allclose(s.send(far).q, hi + cfg.airborne_target_margin)  # but no further
    now = time.perf_counter()
    hot = state(tau_est=np.full(12, 10.0), dq=np.full(12, 10.0))  # 1200 W
    for _ in range(10):
        d.next = hot
        s.read(now)
    assert s.state == SafetyState.POLICY  # under the airborne power limit
    q = Q0.copy()
    q[4] = hi[4] + 0.2  # past joint_margin (0.1), within airborne_joint_margin (1.0)
    d.next = state(q)
    s.read(now)
    assert s.state == SafetyState.POLICY
    for _ in range(6):  # the window closed: the normal power limit trips in 6 ticks
        d.next = hot
        s.read(now + 61.0)
    assert s.faults & Fault.POWER
