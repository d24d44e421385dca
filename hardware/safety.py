"""The safety layer every backend goes through: a state machine around a Driver.

DAMPING -> STANDUP (linear ramp from the measured pose to the default pose, bounded steps)
-> STANDING -> POLICY; any fault latches FAULT, an e-stop ESTOP, the end of a run DONE; all
three send damping only. Guards, checked on every tick: stale state, NaN/inf in the state or
the command, joints past their hard limits, power (sum |tau_est dq| over a limit for more than
N consecutive ticks, like the SDK's PowerProtect), orientation (|roll| or |pitch| past a limit,
suspended for a task's airborne window), e-stop buttons. Every command is clamped to the hard
joint limits and the torque limit before it reaches the driver.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np

from s2r.robots import RobotSpec

from .driver import Driver, DriverError
from .types import JointCommand, RobotState, button_mask, pos_off


class SafetyState(IntEnum):
    DAMPING = 0
    STANDUP = 1
    STANDING = 2
    POLICY = 3
    FAULT = 4
    ESTOP = 5
    DONE = 6


class Fault(IntFlag):
    NONE = 0
    STALE_STATE = 1
    NONFINITE_STATE = 2
    NONFINITE_COMMAND = 4
    JOINT_LIMIT = 8
    POWER = 16
    ORIENTATION = 32
    POLICY_LATE = 64
    ESTOP_BUTTON = 128
    ESTOP_SIGNAL = 256
    DRIVER_ERROR = 512


ACTIVE = (SafetyState.STANDUP, SafetyState.STANDING, SafetyState.POLICY)
ESTOPS = Fault.ESTOP_BUTTON | Fault.ESTOP_SIGNAL


@dataclass
class SafetyConfig:
    """Limits of the safety layer (defaults for a Go1)."""

    damping_kd: float = 3.0  # Kd of damping mode (Kp 0, q* = PosStopF)
    standup_ticks: int = 400  # ticks of the linear stand-up ramp (0.8 s at 500 Hz)
    standup_kp: float = 20.0
    standup_kd: float = 0.5
    max_step: float = 0.05  # rad per tick bound on the ramp's q*
    state_timeout: float = 0.010  # s without a fresh state -> damping
    first_state_timeout: float = 1.0  # s to wait for the very first state
    joint_margin: float = 0.1  # rad past the hard limits that trips (STANDING/POLICY)
    power_limit: float = 2000.0  # W of sum |tau_est dq|
    power_ticks: int = 5  # consecutive ticks over the limit tolerated
    # the task's airborne window (after a flip's trigger, for at most the task's expected
    # duration) relaxes the limits the flip needs, as in training: position targets may lie
    # this far past the hard joint limits and need not keep Kp |q* - q| within the torque
    # limit (the push saturates the PD against the joint stops; the motors clip the torque),
    # the measured-joint guard trips at airborne_joint_margin, and the power limit rises to
    # airborne_power_limit
    airborne_target_margin: float = 1.7
    airborne_power_limit: float = 8000.0
    # rad past the hard (SDK) limits that trips inside the window: the flip tucks the rear
    # thighs to ~3.5 rad, past the SDK's 2.966 but inside the range training allows (the
    # released joint-position cost: thigh <= 4.0; the model's joint range: 4.5), and a
    # saturated push presses a calf ~0.3 rad into MuJoCo's soft joint stop
    airborne_joint_margin: float = 1.0
    orientation_limit: float = 1.6  # rad of |roll| or |pitch|
    kp_max: float = 100.0
    kd_max: float = 10.0
    estop_buttons: str = "B"  # held together, e.g. 'L2+B'


def roll_pitch(quat: np.ndarray) -> tuple[float, float]:
    """ZYX Euler roll and pitch of a w x y z quaternion (pitch past 90 deg reads as roll ~pi)."""
    w, x, y, z = (float(v) for v in quat)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    return roll, math.asin(s)


class SafeDriver:
    """Wraps a Driver; the control loop only talks to this."""

    def __init__(
        self, driver: Driver, robot: RobotSpec, cfg: SafetyConfig | None = None,
        allow_real: bool = False,
    ):  # fmt: skip
        if driver.is_real and not allow_real:
            raise DriverError(
                f"backend {driver.name!r} would move a real robot: pass "
                "--i-am-next-to-a-real-robot (loopback addresses and virtual CAN channels are "
                "recognized as not real)"
            )
        self.driver, self.robot = driver, robot
        self.cfg = cfg = cfg or SafetyConfig()
        a = robot.arrays()
        self.q_default = a["default_q"]
        self.q_lo, self.q_hi = a["hard_q_min"], a["hard_q_max"]
        self.tau_lim = a["torque_limit"]
        self.J = robot.num_joints
        self.state = SafetyState.DAMPING
        self.faults = Fault.NONE
        self.reason = ""
        self.estop_mask = button_mask(tuple(cfg.estop_buttons.split("+")))
        self.last: RobotState | None = None
        self.t_fresh = 0.0
        self.t_start = 0.0
        self.power_count = 0
        self.power = 0.0
        self.suspend_until = -math.inf
        self._ramp_k = 0
        self._ramp_from: np.ndarray | None = None
        self._q_prev: np.ndarray | None = None
        self.t_trip: float | None = None  # when a fault or e-stop latched
        self.t_damping: float | None = None  # first damping command sent after that
        self.events: list[tuple[float, str, str]] = []
        self.sent_state, self.sent_faults = self.state, self.faults
        self._damp = JointCommand.damping(self.J, cfg.damping_kd)

    # ---------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        self.driver.connect()
        self.t_start = time.perf_counter()

    def close(self) -> None:
        self.driver.close()

    @property
    def stopped(self) -> bool:
        """True once the run can only end in damping (fault, e-stop, done)."""
        return self.state in (SafetyState.FAULT, SafetyState.ESTOP, SafetyState.DONE)

    def _event(self, kind: str, detail: str) -> None:
        self.events.append((time.perf_counter(), kind, detail))

    def trip(self, fault: Fault, detail: str = "") -> None:
        """Latch a fault (or an e-stop): damping from the next send on."""
        if fault & ESTOPS and self.state not in (SafetyState.FAULT, SafetyState.ESTOP):
            new = SafetyState.ESTOP
        elif self.state in (SafetyState.FAULT, SafetyState.ESTOP):
            new = self.state
        else:
            new = SafetyState.FAULT
        if self.state != new or not (self.faults & fault):
            self._event("trip", f"{fault.name}: {detail}")
        if self.t_trip is None:
            self.t_trip = time.perf_counter()
            self.reason = f"{fault.name}: {detail}" if detail else str(fault.name)
        self.faults |= fault
        self.state = new

    def finish(self) -> None:
        """The end of a run: damping."""
        if not self.stopped:
            self.state = SafetyState.DONE
            self._event("done", "")

    def request_standup(self) -> bool:
        """From DAMPING with a fresh state: start the ramp to the default pose."""
        if self.state != SafetyState.DAMPING or self.last is None:
            return False
        self._ramp_from = self.last.q.copy()
        self._q_prev = self._ramp_from.copy()
        self._ramp_k = 0
        self.state = SafetyState.STANDUP
        self._event("state", "STANDUP")
        return True

    def request_policy(self) -> bool:
        """From STANDING only: hand the joints to the policy."""
        if self.state != SafetyState.STANDING:
            return False
        self.state = SafetyState.POLICY
        self._event("state", "POLICY")
        return True

    def suspend_orientation(self, until: float) -> None:
        """Open the airborne window until perf_counter time `until`: no orientation guard,
        targets up to airborne_target_margin past the hard limits, the airborne power limit
        and joint-limit margin."""
        self.suspend_until = until

    def airborne(self, now: float) -> bool:
        """Whether perf_counter time `now` is inside the airborne window."""
        return now < self.suspend_until

    # ---------------------------------------------------------------- reading
    def read(self, now: float | None = None) -> RobotState | None:
        """Poll the driver and run every state guard; returns the fresh state or None."""
        now = time.perf_counter() if now is None else now
        try:
            s = self.driver.read()
        except Exception as e:  # a link error is a fault, never a crash in mid-air
            self.trip(Fault.DRIVER_ERROR, repr(e))
            s = None
        if s is None:
            ref = self.t_fresh if self.last is not None else self.t_start
            limit = (
                self.cfg.state_timeout if self.last is not None else self.cfg.first_state_timeout
            )
            if now - ref > limit and not self.stopped:
                self.trip(Fault.STALE_STATE, f"no state for {1e3 * (now - ref):.1f} ms")
            return None
        if not s.finite():
            self.trip(Fault.NONFINITE_STATE, "NaN or inf in the robot state")
            return None
        self.last, self.t_fresh = s, now
        self._guards(s, now)
        return s

    def _guards(self, s: RobotState, now: float) -> None:
        c = self.cfg
        if s.pressed(self.estop_mask):
            self.trip(Fault.ESTOP_BUTTON, f"remote {c.estop_buttons}")
        self.power = float(np.abs(s.tau_est * s.dq).sum())
        air = self.airborne(now)
        limit = c.airborne_power_limit if air else c.power_limit
        self.power_count = self.power_count + 1 if self.power > limit else 0
        if self.power_count > c.power_ticks:
            self.trip(Fault.POWER, f"{self.power:.0f} W for {self.power_count} ticks")
        if self.state in (SafetyState.STANDING, SafetyState.POLICY):
            m = c.airborne_joint_margin if air else c.joint_margin
            bad = (s.q < self.q_lo - m) | (s.q > self.q_hi + m)
            if bad.any():
                j = int(np.flatnonzero(bad)[0])
                self.trip(Fault.JOINT_LIMIT, f"{self.robot.joint_names[j]} at {s.q[j]:.3f} rad")
        if self.state in ACTIVE and not air:
            roll, pitch = roll_pitch(s.quat)
            if max(abs(roll), abs(pitch)) > c.orientation_limit:
                self.trip(Fault.ORIENTATION, f"roll {roll:.2f} pitch {pitch:.2f}")

    # ---------------------------------------------------------------- commanding
    def clamp(self, cmd: JointCommand) -> JointCommand:
        """Hard joint limits on q*, torque limit on tau_ff and on the position term, gains."""
        c = cmd.copy()
        c.kp = np.clip(c.kp, 0.0, self.cfg.kp_max)
        c.kd = np.clip(c.kd, 0.0, self.cfg.kd_max)
        c.tau_ff = np.clip(c.tau_ff, -self.tau_lim, self.tau_lim)
        on = ~pos_off(c.q)
        air = self.airborne(time.perf_counter())
        m = self.cfg.airborne_target_margin if air else 0.0
        q = np.clip(c.q, self.q_lo - m, self.q_hi + m)
        # Kp |q* - q| alone may not exceed the torque limit, except in the airborne window:
        # there the motors' own torque limit bounds the push (as training's per-step clip),
        # while a target pulled in to the bound would let the torque fade within the 20 ms
        # policy period as the joint closes in on it
        if self.last is not None and not air:
            span = self.tau_lim / np.maximum(c.kp, 1e-9)
            q = np.clip(q, self.last.q - span, self.last.q + span)
        c.q = np.where(on, q, c.q)
        return c

    def _ramp(self) -> JointCommand:
        n = max(1, self.cfg.standup_ticks)
        self._ramp_k += 1
        a = min(1.0, self._ramp_k / n)
        target = self._ramp_from + a * (self.q_default - self._ramp_from)
        step = np.clip(target - self._q_prev, -self.cfg.max_step, self.cfg.max_step)
        q = self._q_prev + step
        self._q_prev = q
        if a >= 1.0 and np.allclose(q, self.q_default, atol=1e-9):
            self.state = SafetyState.STANDING
            self._event("state", "STANDING")
        return JointCommand.position(q, self.cfg.standup_kp, self.cfg.standup_kd)

    def command_for(self, desired: JointCommand | None) -> JointCommand:
        """What the current state sends, given the policy's desired command. The state it was
        decided in is kept in `sent_state`/`sent_faults` (a signal may change `state` later)."""
        st = self.state
        self.sent_state, self.sent_faults = st, self.faults
        if st == SafetyState.STANDUP:
            return self.clamp(self._ramp())
        if st == SafetyState.STANDING:
            return self.clamp(
                JointCommand.position(self.q_default, self.cfg.standup_kp, self.cfg.standup_kd)
            )
        if st == SafetyState.POLICY:
            if desired is None:
                return self.command_for_hold()
            parts = (desired.q, desired.dq, desired.kp, desired.kd, desired.tau_ff)
            if not all(np.isfinite(p).all() for p in parts):
                self.trip(Fault.NONFINITE_COMMAND, "NaN or inf in the policy command")
                self.sent_state, self.sent_faults = self.state, self.faults
                return self._damp
            return self.clamp(desired)
        return self._damp

    def command_for_hold(self) -> JointCommand:
        return self.clamp(
            JointCommand.position(self.q_default, self.cfg.standup_kp, self.cfg.standup_kd)
        )

    def send(self, desired: JointCommand | None = None) -> JointCommand:
        """Send the state machine's command for this tick; returns what was sent."""
        cmd = self.command_for(desired)
        try:
            self.driver.send(cmd)
        except Exception as e:
            self.trip(Fault.DRIVER_ERROR, repr(e))
            cmd = self._damp
            self.sent_state, self.sent_faults = self.state, self.faults
            try:
                self.driver.send(cmd)
            except Exception:
                pass
        if self.t_damping is None and self.t_trip is not None and self.stopped:
            self.t_damping = time.perf_counter()
        return cmd

    @property
    def time_to_damping(self) -> float | None:
        """Seconds from the trip to the first damping command, once both happened."""
        if self.t_trip is None or self.t_damping is None:
            return None
        return self.t_damping - self.t_trip
