"""Plain data the hardware layer passes around: one robot state, one joint command.

Arrays are float64 in the robot's joint order (for the Go1 the SDK order FR, FL, RR, RL x hip,
thigh, calf). Nothing here knows a wire format.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Unitree sentinels: a q* of POS_STOP_F switches the position term off, VEL_STOP_F the velocity
# term (SPEC §6). Every backend honours them.
POS_STOP_F = 2.146e9
VEL_STOP_F = 16000.0
MODE_SERVO = 0x0A
MODE_DAMPING = 0x00  # the SDK's own damping/off mode

# wirelessRemote button bits (u16 at +2), SPEC §6
BUTTONS = (
    "R1", "L1", "start", "select", "R2", "L2", "F1", "F2",
    "A", "B", "X", "Y", "up", "right", "down", "left",
)  # fmt: skip
STICKS = ("lx", "rx", "ry", "L2", "ly")


def button_mask(names: tuple[str, ...] | list[str]) -> int:
    """Bit mask of the named remote buttons."""
    mask = 0
    for n in names:
        if n not in BUTTONS:
            raise ValueError(f"unknown button {n!r}; known: {', '.join(BUTTONS)}")
        mask |= 1 << BUTTONS.index(n)
    return mask


def pos_off(q: np.ndarray) -> np.ndarray:
    """True where a q* is the PosStopF sentinel (position term off)."""
    return np.abs(q) >= 1e9


def vel_off(dq: np.ndarray) -> np.ndarray:
    """True where a dq* is the VelStopF sentinel (velocity term off)."""
    return np.abs(dq) >= VEL_STOP_F * 0.999


@dataclass
class RobotState:
    """One reading of the robot. `t` is the host's perf_counter when it was received."""

    q: np.ndarray
    dq: np.ndarray
    tau_est: np.ndarray
    quat: np.ndarray  # IMU orientation, w x y z, body to world
    gyro: np.ndarray  # rad/s, body frame
    acc: np.ndarray  # m/s^2, body frame (specific force: +9.81 z standing still)
    foot_force: np.ndarray  # per foot (N for the mock; raw sensor units on a Go1)
    buttons: int = 0  # bit i = BUTTONS[i]
    sticks: np.ndarray = field(default_factory=lambda: np.zeros(5))  # STICKS order
    tick: int = 0  # the robot's own counter (ms on a Go1, physics steps in the mock)
    t: float = 0.0
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # e.g. the mock's true base pose

    def pressed(self, mask: int) -> bool:
        """True when every button of `mask` is held."""
        return mask != 0 and (self.buttons & mask) == mask

    def finite(self) -> bool:
        """False when any number of the reading is NaN or inf."""
        parts = (self.q, self.dq, self.tau_est, self.quat, self.gyro, self.acc, self.foot_force)
        return all(np.isfinite(p).all() for p in parts) and bool(np.isfinite(self.sticks).all())


@dataclass
class JointCommand:
    """Per-joint motor command: tau = tau_ff + kp (q - q_meas) + kd (dq - dq_meas)."""

    mode: np.ndarray  # uint8 per joint
    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau_ff: np.ndarray

    @classmethod
    def damping(cls, n: int, kd: float) -> JointCommand:
        """Servo mode with Kp 0, q* = PosStopF, dq* = 0: a pure velocity damper."""
        return cls(
            mode=np.full(n, MODE_SERVO, dtype=np.uint8),
            q=np.full(n, POS_STOP_F),
            dq=np.zeros(n),
            kp=np.zeros(n),
            kd=np.full(n, float(kd)),
            tau_ff=np.zeros(n),
        )

    @classmethod
    def position(
        cls, q: np.ndarray, kp: np.ndarray | float, kd: np.ndarray | float
    ) -> JointCommand:
        """Servo mode PD towards q with zero velocity target and no feed-forward."""
        n = len(q)
        return cls(
            mode=np.full(n, MODE_SERVO, dtype=np.uint8),
            q=np.asarray(q, dtype=np.float64).copy(),
            dq=np.zeros(n),
            kp=np.broadcast_to(np.asarray(kp, dtype=np.float64), (n,)).copy(),
            kd=np.broadcast_to(np.asarray(kd, dtype=np.float64), (n,)).copy(),
            tau_ff=np.zeros(n),
        )

    def copy(self) -> JointCommand:
        return JointCommand(
            self.mode.copy(), self.q.copy(), self.dq.copy(), self.kp.copy(), self.kd.copy(),
            self.tau_ff.copy(),
        )  # fmt: skip

    def is_damping(self) -> bool:
        """True when no joint has a position term (all Kp 0 or q* off)."""
        return bool(np.all((self.kp == 0) | pos_off(self.q)))
