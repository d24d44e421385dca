"""`s2r fake-robot --protocol udp`: the mock Go1 served over the real UDP protocol.

Bound to a loopback address only. Lockstep like the mock: every valid LowCmd is applied (after
the injected command latency), the physics steps once, and the reading (after state latency,
loss, noise and faults) goes back to the sender as a LowState. Rejected LowCmds are counted.
"""

from __future__ import annotations

import ipaddress
import socket
import threading
import time

from s2r.robots import RobotSpec

from .go1_wire import DecodeError, LowCmd, decode_lowcmd, encode_lowstate, encode_remote
from .mock import Imperfections, MockConfig, read_sim, sim_config
from .safety import roll_pitch
from .sim import Go1Sim
from .types import JointCommand


def command_from_lowcmd(c: LowCmd, n: int) -> JointCommand:
    return JointCommand(c.mode[:n], c.q[:n], c.dq[:n], c.kp[:n], c.kd[:n], c.tau[:n])


class FakeUdpRobot:
    """A simulated Go1 answering LowCmd datagrams on host:port."""

    def __init__(self, robot: RobotSpec, port: int, cfg: MockConfig | None = None,
                 host: str = "127.0.0.1"):  # fmt: skip
        if not ipaddress.ip_address(host).is_loopback:
            raise ValueError(f"the fake robot serves on loopback only, not {host}")
        self.robot, self.cfg = robot, cfg or MockConfig()
        self.sim = Go1Sim(robot, sim_config(self.cfg))
        self.link = Imperfections(self.cfg, robot, self.cfg.timestep)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.rejected = {"length": 0, "head": 0, "level": 0, "crc": 0}
        self.rx = self.tx = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def handle(self, data: bytes) -> bytes | None:
        """One datagram in, the LowState answer (or None) out."""
        try:
            c = decode_lowcmd(data)
        except DecodeError as e:
            self.rejected[e.reason] += 1
            return None
        self.rx += 1
        due = self.link.command(command_from_lowcmd(c, self.robot.num_joints))
        if due is not None:
            self.sim.apply(due)
        self.sim.step()
        s = self.link.reading(read_sim(self.sim, self.robot))
        if s is None:
            return None
        roll, pitch = roll_pitch(s.quat)
        return encode_lowstate(
            s.q, s.dq, s.tau_est, s.quat, s.gyro, s.acc, s.foot_force, s.tick,
            rpy=(roll, pitch, 0.0), remote=encode_remote(s.buttons, s.sticks),
        )  # fmt: skip

    def serve(self, duration: float | None = None) -> None:
        """Answer until stop() or `duration` seconds."""
        end = None if duration is None else time.perf_counter() + duration
        while not self._stop.is_set() and (end is None or time.perf_counter() < end):
            try:
                data, addr = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                break
            out = self.handle(data)
            if out is not None:
                self.sock.sendto(out, addr)
                self.tx += 1

    def start(self) -> FakeUdpRobot:
        """Serve in a background thread (tests)."""
        self._thread = threading.Thread(target=self.serve, daemon=True, name="fake-udp-robot")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock.close()

    def counters(self) -> dict[str, int]:
        return {
            "rx": self.rx,
            "tx": self.tx,
            **{f"rx_bad_{k}": v for k, v in self.rejected.items()},
        }
