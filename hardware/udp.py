"""The `udp` backend: the Go1 low-level protocol (SPEC §6) over a UDP socket, pure Python.

The client sends first; the robot answers every LowCmd with a LowState to the sender.
read() drains the socket without blocking and returns the newest valid LowState; every
rejected datagram is counted by reason (length, head, level flag, CRC, wrong sender).
A robot address outside 127.0.0.0/8 is a real robot (see SafeDriver's flag).
"""

from __future__ import annotations

import ipaddress
import socket
import time
from dataclasses import dataclass

import numpy as np

from s2r.robots import RobotSpec

from .driver import Driver, DriverError
from .go1_wire import LEVEL_LOW, DecodeError, decode_lowstate, encode_lowcmd
from .types import MODE_DAMPING, JointCommand, RobotState

REJECT_REASONS = ("length", "head", "level", "crc", "source")


@dataclass
class UdpConfig:
    robot_ip: str = "192.168.123.10"
    robot_port: int = 8007
    local_ip: str = ""  # '' = all interfaces
    local_port: int = 8090  # 0 = any free port
    connect_timeout: float = 1.0  # s to get the first LowState
    level: int = LEVEL_LOW
    rx_buffer: int = 1 << 16


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def state_from_lowstate(ls, n: int, t: float) -> RobotState:
    return RobotState(
        q=ls.q[:n].copy(), dq=ls.dq[:n].copy(), tau_est=ls.tau_est[:n].copy(), quat=ls.quat,
        gyro=ls.gyro, acc=ls.acc, foot_force=ls.foot_force, buttons=ls.buttons,
        sticks=ls.sticks, tick=ls.tick, t=t,
    )  # fmt: skip


class UdpDriver(Driver):
    """A Go1 (or `s2r fake-robot`) over the low-level UDP protocol."""

    name = "udp"
    Config = UdpConfig

    def __init__(self, robot: RobotSpec, config: UdpConfig | None = None):
        super().__init__(robot, config or UdpConfig())
        self.sock: socket.socket | None = None
        self.addr = (self.config.robot_ip, self.config.robot_port)
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.tx = self.rx = 0

    @property
    def is_real(self) -> bool:
        return not is_loopback(self.config.robot_ip)

    def connect(self) -> None:
        c = self.config
        self.addr = (socket.gethostbyname(c.robot_ip), c.robot_port)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, c.rx_buffer)
        s.bind((c.local_ip, c.local_port))
        s.setblocking(False)
        self.sock = s
        off = np.zeros(self.robot.num_joints)
        idle = JointCommand(np.full(len(off), MODE_DAMPING, np.uint8), off, off, off, off, off)
        deadline = time.perf_counter() + c.connect_timeout
        while time.perf_counter() < deadline:  # motors off until the safety layer takes over
            self.send(idle)
            time.sleep(0.005)
            st = self.read()
            if st is not None:
                self._first = st
                return
        self.close()
        raise DriverError(
            f"no LowState from {c.robot_ip}:{c.robot_port} within {c.connect_timeout} s "
            f"(rejected datagrams: {self.rejected})"
        )

    def read(self) -> RobotState | None:
        if self.sock is None:
            raise DriverError("udp driver is not connected")
        first = getattr(self, "_first", None)
        if first is not None:
            self._first = None
            return first
        newest = None
        while True:
            try:
                data, src = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            if src != self.addr:
                self.rejected["source"] += 1
                continue
            try:
                newest = decode_lowstate(data, self.config.level)
            except DecodeError as e:
                self.rejected[e.reason] += 1
                continue
            self.rx += 1
        if newest is None:
            return None
        return state_from_lowstate(newest, self.robot.num_joints, time.perf_counter())

    def send(self, cmd: JointCommand) -> None:
        if self.sock is None:
            raise DriverError("udp driver is not connected")
        pkt = encode_lowcmd(cmd.mode, cmd.q, cmd.dq, cmd.tau_ff, cmd.kp, cmd.kd, self.config.level)
        try:
            self.sock.sendto(pkt, self.addr)
        except (BlockingIOError, ConnectionRefusedError):
            return
        self.tx += 1

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def counters(self) -> dict[str, int]:
        return {
            "tx": self.tx,
            "rx": self.rx,
            **{f"rx_bad_{k}": v for k, v in self.rejected.items()},
        }
