"""The `can` backend: MIT-protocol joint motors (SPEC §7) on any python-can interface.

One CAN id per joint (11-bit ids, `is_extended_id=False`), per-motor value ranges, direction
and zero offset (joint = direction * motor + offset). connect() enters motor mode on every
motor and requires a reply from each; close() sends damping then exits motor mode. Zeroing
(`zero()`) is never automatic. The IMU comes from a pluggable `ImuSource`; foot forces and
the remote are not on this bus (zeros). `interface='virtual'` is recognized as not real.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import can
import numpy as np

from s2r.robots import RobotSpec

from .driver import Driver, DriverError
from .imu import ImuSource, make_imu
from .mit import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    FrameError,
    MotorRange,
    pack_command,
    unpack_reply,
)
from .types import MODE_SERVO, JointCommand, RobotState, pos_off, vel_off


@dataclass
class CanConfig:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    motor_ids: tuple[str, ...] = tuple(str(i) for i in range(1, 13))  # joint order
    master_id: int = 0
    # per motor 'p_max,v_max,t_max,kp_max,kd_max'; one entry = the same for all
    ranges: tuple[str, ...] = ("12.5,45,18,500,5",)
    directions: tuple[str, ...] = ("1",)  # per motor +1/-1; one entry = all
    offsets: tuple[str, ...] = ("0",)  # rad, joint = direction * motor + offset
    imu: str = "null"
    reply_timeout: float = 0.1  # s for each special-frame reply at connect


def _per_motor(vals: tuple[str, ...], n: int, what: str) -> list[str]:
    if len(vals) == 1:
        return list(vals) * n
    if len(vals) != n:
        raise ValueError(f"{what}: {len(vals)} entries for {n} motors")
    return list(vals)


class CanDriver(Driver):
    """Twelve MIT motors and an IMU source."""

    name = "can"
    Config = CanConfig

    def __init__(self, robot: RobotSpec, config: CanConfig | None = None):
        super().__init__(robot, config or CanConfig())
        c, n = self.config, robot.num_joints
        self.ids = [int(x, 0) for x in c.motor_ids]
        if len(self.ids) != n or len(set(self.ids)) != n:
            raise ValueError(f"motor_ids must name {n} distinct ids, got {c.motor_ids}")
        self.ranges = [
            MotorRange(*(float(v) for v in r.split(","))) for r in _per_motor(c.ranges, n, "ranges")
        ]
        self.dir = np.array([float(v) for v in _per_motor(c.directions, n, "directions")])
        self.off = np.array([float(v) for v in _per_motor(c.offsets, n, "offsets")])
        self.index = {mid: j for j, mid in enumerate(self.ids)}
        self.bus: can.BusABC | None = None
        self.imu: ImuSource | None = None
        self.p, self.v, self.t = np.zeros(n), np.zeros(n), np.zeros(n)
        self.fresh = np.zeros(n, dtype=bool)
        self.stats = {"tx": 0, "rx": 0, "rx_bad": 0, "rx_foreign": 0}

    @property
    def is_real(self) -> bool:
        return self.config.interface != "virtual"

    def connect(self) -> None:
        c = self.config
        kw = {} if c.interface == "virtual" else {"bitrate": c.bitrate}
        try:
            self.bus = can.Bus(interface=c.interface, channel=c.channel, **kw)
        except (can.CanError, OSError, ImportError) as e:
            raise DriverError(f"cannot open CAN {c.interface}:{c.channel}: {e}") from e
        self.imu = make_imu(c.imu)
        missing = [mid for mid in self.ids if not self._special(mid, ENTER_MOTOR_MODE)]
        if missing:
            self.close()
            raise DriverError(f"motors {missing} did not answer 'enter motor mode' on {c.channel}")

    def _special(self, mid: int, payload: bytes) -> bool:
        """Send a special frame and wait for that motor's reply."""
        self._tx(mid, payload)
        deadline = time.perf_counter() + self.config.reply_timeout
        while time.perf_counter() < deadline:
            msg = self.bus.recv(timeout=max(0.0, deadline - time.perf_counter()))
            if msg is not None and self._rx(msg) == mid:
                return True
        return False

    def zero(self) -> list[int]:
        """Set the current position of every motor as its zero (explicit only); the ids that
        answered."""
        return [mid for mid in self.ids if self._special(mid, SET_ZERO)]

    def _tx(self, mid: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=mid, data=data, is_extended_id=False))
        self.stats["tx"] += 1

    def _rx(self, msg: can.Message) -> int | None:
        """Store one reply; returns its motor id (None: not a reply of ours)."""
        if msg.arbitration_id != self.config.master_id or msg.is_extended_id:
            self.stats["rx_foreign"] += 1
            return None
        try:
            mid = msg.data[0] if len(msg.data) else -1
            j = self.index[mid]
            _, p, v, t = unpack_reply(bytes(msg.data), self.ranges[j])
        except (KeyError, FrameError):
            self.stats["rx_bad"] += 1
            return None
        self.p[j], self.v[j], self.t[j] = p, v, t
        self.fresh[j] = True
        self.stats["rx"] += 1
        return mid

    def read(self) -> RobotState | None:
        if self.bus is None:
            raise DriverError("can driver is not connected")
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            self._rx(msg)
        if not self.fresh.all():
            return None
        self.fresh[:] = False
        imu = self.imu.read()
        if imu is None:
            return None
        d = self.dir
        return RobotState(
            q=d * self.p + self.off, dq=d * self.v, tau_est=d * self.t, quat=imu.quat,
            gyro=imu.gyro, acc=imu.acc, foot_force=np.zeros(len(self.robot.feet)),
            t=time.perf_counter(),
        )  # fmt: skip

    def send(self, cmd: JointCommand) -> None:
        if self.bus is None:
            raise DriverError("can driver is not connected")
        servo = cmd.mode == MODE_SERVO
        p_on, v_on = ~pos_off(cmd.q) & servo, ~vel_off(cmd.dq) & servo
        d = self.dir
        p = np.where(p_on, (cmd.q - self.off) * d, 0.0)
        v = np.where(v_on, cmd.dq * d, 0.0)
        kp = np.where(p_on, cmd.kp, 0.0)
        kd = np.where(v_on, cmd.kd, 0.0)
        t = np.where(servo, cmd.tau_ff * d, 0.0)
        for j, mid in enumerate(self.ids):
            self._tx(mid, pack_command(p[j], v[j], kp[j], kd[j], t[j], self.ranges[j]))

    def close(self) -> None:
        if self.bus is None:
            return
        try:
            self.send(JointCommand.damping(self.robot.num_joints, 3.0))
            for mid in self.ids:
                self._tx(mid, EXIT_MOTOR_MODE)
        except can.CanError:
            pass
        finally:
            self.bus.shutdown()
            self.bus = None
            if self.imu is not None:
                self.imu.close()

    def counters(self) -> dict[str, int]:
        return dict(self.stats)
