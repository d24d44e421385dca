"""The `mock` backend: an in-process simulated Go1 (see hardware.sim) behind the Driver API.

Lockstep: send() applies the command (after the injected command latency) and steps the
physics once, so one driver tick is one physics step of 2 ms. read() returns the reading of
the current tick after state latency, packet loss, sensor noise and scheduled faults; its
`extra` holds the true base position and quaternion for the deployment log.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from s2r.robots import RobotSpec

from .driver import Driver, DriverError
from .faults import FaultInjector
from .sim import Go1Sim, SimConfig
from .types import JointCommand, RobotState


@dataclass
class MockConfig(SimConfig):
    """SimConfig plus the link and sensor imperfections of the mock."""

    latency_ticks: int = 0  # state reaches the host this many ticks late
    # commands reach the motors this many ticks late: 15 ticks = 30 ms, the Go1's
    # command-to-motor delay that training always applies (SPEC: 6 physics steps); a flip
    # policy trained with it fails without it (s2r eval with action_lag 0: 0 of 20)
    cmd_latency_ticks: int = 15
    packet_loss: float = 0.0  # probability a reading is lost
    q_noise: float = 0.0  # std of joint position noise, rad
    dq_noise: float = 0.0  # rad/s
    gyro_noise: float = 0.0  # rad/s
    acc_noise: float = 0.0  # m/s^2
    faults: tuple[str, ...] = ()  # see hardware.faults
    seed: int = 0


def sim_config(cfg: SimConfig) -> SimConfig:
    """The SimConfig part of a MockConfig (or any subclass)."""
    return SimConfig(**{f.name: getattr(cfg, f.name) for f in fields(SimConfig)})


def read_sim(sim: Go1Sim, robot: RobotSpec) -> RobotState:
    """The true reading of a simulated robot (no noise, no faults)."""
    quat, gyro, acc = sim.imu()
    pos, bquat = sim.base_pose()
    return RobotState(
        q=sim.joint_q(),
        dq=sim.joint_dq(),
        tau_est=sim.joint_tau(),
        quat=quat,
        gyro=gyro,
        acc=acc,
        foot_force=sim.foot_force(),
        tick=sim.ticks,
        extra={"base_pos": pos, "base_quat": bquat},
    )


class Imperfections:
    """Latency, loss, noise and faults between a simulated robot and the host."""

    def __init__(self, cfg: MockConfig, robot: RobotSpec, dt: float):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.faults = FaultInjector(cfg.faults, dt, np.asarray(robot.hard_q_max))
        self.states: deque[RobotState] = deque()
        self.cmds: deque[JointCommand] = deque()

    def command(self, cmd: JointCommand) -> JointCommand | None:
        """The command that reaches the motors this tick: the one sent cmd_latency_ticks ago
        (the first command stands in for the ticks before it, so latency starts with it)."""
        if not self.cmds:
            self.cmds.extend(cmd.copy() for _ in range(self.cfg.cmd_latency_ticks))
        self.cmds.append(cmd.copy())
        if len(self.cmds) > self.cfg.cmd_latency_ticks:
            return self.cmds.popleft()
        return None

    def reading(self, s: RobotState) -> RobotState | None:
        """The reading the host gets this tick, or None."""
        c = self.cfg
        self.states.append(s)
        if len(self.states) <= c.latency_ticks:
            return None
        s = self.states.popleft()
        if self.faults.silent(s.tick) or (c.packet_loss and self.rng.random() < c.packet_loss):
            return None
        r = self.rng
        if c.q_noise:
            s.q = s.q + r.normal(0, c.q_noise, s.q.shape)
        if c.dq_noise:
            s.dq = s.dq + r.normal(0, c.dq_noise, s.dq.shape)
        if c.gyro_noise:
            s.gyro = s.gyro + r.normal(0, c.gyro_noise, 3)
        if c.acc_noise:
            s.acc = s.acc + r.normal(0, c.acc_noise, 3)
        return self.faults.apply(s.tick, s)


class MockDriver(Driver):
    """A simulated Go1 in this process."""

    name = "mock"
    Config = MockConfig

    def __init__(self, robot: RobotSpec, config: MockConfig | None = None):
        super().__init__(robot, config or MockConfig())
        if abs(self.config.timestep - self.dt) > 1e-12:
            raise DriverError(f"mock timestep must be the driver tick {self.dt} s")
        self.sim: Go1Sim | None = None
        self.last_cmd: JointCommand | None = None

    def connect(self) -> None:
        self.sim = Go1Sim(self.robot, sim_config(self.config))
        self.link = Imperfections(self.config, self.robot, self.dt)

    @property
    def faults(self) -> FaultInjector:
        return self.link.faults

    def read(self) -> RobotState | None:
        if self.sim is None:
            raise DriverError("mock driver is not connected")
        s = self.link.reading(read_sim(self.sim, self.robot))
        if s is not None:
            s.t = time.perf_counter()
        return s

    def send(self, cmd: JointCommand) -> None:
        if self.sim is None:
            raise DriverError("mock driver is not connected")
        self.last_cmd = cmd
        due = self.link.command(cmd)
        if due is not None:
            self.sim.apply(due)
        self.sim.step()

    def close(self) -> None:
        self.sim = None
