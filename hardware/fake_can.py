"""A fake MIT motor bus for the `can` backend's tests: twelve motors driven by the mock sim.

On python-can's `virtual` interface (in-process) or any other (e.g. socketcan vcan0). Every
frame to a motor id gets a reply to the master id (SPEC §7): special frames at once (enter and
exit motor mode, set zero), command frames once every motor of the round has its command: then
the physics steps one tick and each motor answers with its new position, velocity and torque.
Motors out of motor mode apply no torque. The sim's IMU is offered as the IMU source
'fake:<channel>' for the CanDriver.
"""

from __future__ import annotations

import threading

import can
import numpy as np

from s2r.robots import RobotSpec

from .imu import ImuReading, ImuSource, register_imu, unregister_imu
from .mit import SPECIAL, FrameError, MotorRange, pack_reply, unpack_command
from .mock import Imperfections, MockConfig, read_sim, sim_config
from .sim import Go1Sim
from .timing import Priority
from .types import MODE_SERVO, JointCommand


class FakeMotorBus:
    """Motors 1..12 (by default) on one CAN channel, answering a CanDriver."""

    def __init__(
        self, robot: RobotSpec, channel: str = "s2r-fake", interface: str = "virtual",
        cfg: MockConfig | None = None, motor_ids: list[int] | None = None,
        motor_range: MotorRange | None = None, master_id: int = 0, priority: str = "auto",
    ):  # fmt: skip
        self.robot, self.channel, self.priority = robot, channel, priority
        self.cfg = cfg or MockConfig()
        self.sim = Go1Sim(robot, sim_config(self.cfg))
        self.link = Imperfections(self.cfg, robot, self.cfg.timestep)
        n = robot.num_joints
        self.ids = motor_ids or list(range(1, n + 1))
        self.index = {m: j for j, m in enumerate(self.ids)}
        self.range = motor_range or MotorRange()
        self.master_id = master_id
        self.enabled = np.zeros(n, dtype=bool)
        self.zero = np.zeros(n)
        self.cmd = JointCommand.damping(n, 0.0)
        self.cmd.mode[:] = 0
        self.pending: list[int] = []
        self.lock = threading.Lock()
        self.bus = can.Bus(interface=interface, channel=channel)
        self.frames = {"command": 0, "enter": 0, "exit": 0, "zero": 0, "bad": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.imu_name = f"fake:{channel}"
        register_imu(self.imu_name, lambda: SimImu(self))
        self._reading = read_sim(self.sim, robot)

    def _reply(self, j: int) -> None:
        s = self._reading
        p = s.q[j] - self.zero[j]
        data = pack_reply(self.ids[j], p, s.dq[j], s.tau_est[j], self.range)
        self.bus.send(can.Message(arbitration_id=self.master_id, data=data, is_extended_id=False))

    def handle(self, msg: can.Message) -> None:
        """One frame from the master."""
        j = self.index.get(msg.arbitration_id)
        if j is None or msg.is_extended_id:
            return
        data = bytes(msg.data)
        kind = SPECIAL.get(data)
        if kind is not None:
            self.frames[kind] += 1
            with self.lock:
                if kind == "enter":
                    self.enabled[j] = True
                elif kind == "exit":
                    self.enabled[j] = False
                else:
                    self.zero[j] = self._reading.q[j]
            self._reply(j)
            return
        try:
            p, v, kp, kd, t = unpack_command(data, self.range)
        except FrameError:
            self.frames["bad"] += 1
            return
        self.frames["command"] += 1
        on = self.enabled[j]
        c = self.cmd
        c.mode[j] = MODE_SERVO if on else 0
        c.q[j], c.dq[j] = p + self.zero[j], v
        c.kp[j], c.kd[j], c.tau_ff[j] = (kp, kd, t) if on else (0.0, 0.0, 0.0)
        if j in self.pending:  # a second command before the round completed: step anyway
            self._step()
        self.pending.append(j)
        if len(self.pending) == len(self.ids):
            self._step()

    def _step(self) -> None:
        with self.lock:
            due = self.link.command(self.cmd)
            if due is not None:
                self.sim.apply(due)
            self.sim.step()
            s = self.link.reading(read_sim(self.sim, self.robot))
            if s is not None:
                self._reading = s
        answered, self.pending = self.pending, []
        if s is not None:
            for j in answered:
                self._reply(j)

    def imu(self) -> ImuReading:
        with self.lock:
            s = self._reading
            return ImuReading(s.quat.copy(), s.gyro.copy(), s.acc.copy())

    def serve(self) -> None:
        prio = Priority(self.priority, 45)  # answer like motor firmware: promptly
        prio.raise_()
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is not None:
                self.handle(msg)

    def start(self) -> FakeMotorBus:
        self._thread = threading.Thread(target=self.serve, daemon=True, name="fake-motor-bus")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.bus.shutdown()
        unregister_imu(self.imu_name)


class SimImu(ImuSource):
    """The fake bus's simulated IMU (the reading of its latest tick)."""

    def __init__(self, bus: FakeMotorBus):
        self.bus = bus

    def read(self) -> ImuReading:
        return self.bus.imu()
