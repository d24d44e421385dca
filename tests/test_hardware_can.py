"""The can backend against the fake MIT motor bus on python-can's virtual interface."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest
from click.testing import CliRunner
from hardware_testutil import deploy_policy, write_test_policy

from hardware.canbus import CanConfig, CanDriver
from hardware.cli import main
from hardware.fake_can import FakeMotorBus
from hardware.imu import NullImu
from hardware.log import read_log
from hardware.mit import MotorRange, pack_reply, unpack_command
from hardware.safety import SafetyState
from hardware.types import JointCommand
from s2r.robots import GO1


def _settle(cond, timeout: float = 2.0) -> None:
    """Wait for the fake bus thread to have handled the frames already sent."""
    end = time.perf_counter() + timeout
    while not cond() and time.perf_counter() < end:
        time.sleep(0.01)


@pytest.fixture
def bus():
    b = FakeMotorBus(GO1, channel="s2r-test-can").start()
    yield b
    b.stop()


def test_deploy_can_against_fake_motor_bus(tmp_path, bus) -> None:
    pol = deploy_policy(tmp_path)
    d = tmp_path / "log"
    args = [
        "deploy",
        "--backend",
        "can",
        "--policy",
        pol,
        "--duration",
        "1.0",
        "--log",
        str(d),
        "--standup-ticks",
        "200",
        "--settle-s",
        "0.2",
        "--state-timeout",
        "0.05",
        "--json",
        "-o",
        "interface=virtual",
        "-o",
        "channel=s2r-test-can",
        "-o",
        "imu=fake:s2r-test-can",
    ]
    r = CliRunner().invoke(main, args)
    print("\n" + r.output)
    assert r.exit_code == 0, r.output
    _settle(lambda: bus.frames["exit"] == 12)
    assert bus.frames["enter"] == 12 and bus.frames["exit"] == 12 and bus.frames["bad"] == 0
    log = read_log(d)
    assert log.meta["backend"]["name"] == "can" and not log.meta["backend"]["real"]
    assert 49 <= len(log.policy["t"]) <= 51
    pol_rows = log.ticks["safety_state"] == SafetyState.POLICY
    assert log.ticks["fresh"][pol_rows].mean() > 0.5
    assert np.abs(log.ticks["q"][pol_rows] - np.asarray(GO1.default_q)).max() < 1.0
    assert log.ticks["quat"][pol_rows, 0].min() > 0.95  # the sim's IMU, upright


def test_connect_zero_and_random_frames(bus) -> None:
    drv = CanDriver(
        GO1, CanConfig(interface="virtual", channel="s2r-test-can", imu="fake:s2r-test-can")
    )
    drv.connect()
    try:
        assert bus.enabled.all()
        assert drv.zero() == list(range(1, 13)) and bus.frames["zero"] == 12
        drv.send(JointCommand.damping(12, 3.0))
        s = None
        for _ in range(100):
            s = drv.read()
            if s is not None:
                break
            time.sleep(0.005)
        assert s is not None and np.abs(s.q).max() < 0.05  # zeroed at the current pose
        rng = np.random.default_rng(0)
        before = drv.counters()["rx_bad"]
        for _ in range(200):  # short, unknown-id and foreign frames: counted, never a crash
            data = rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes()
            drv._rx(can.Message(arbitration_id=0, data=data, is_extended_id=False))
            drv._rx(
                can.Message(
                    arbitration_id=int(rng.integers(1, 2047)), data=data, is_extended_id=False
                )
            )
        c = drv.counters()
        assert c["rx_bad"] > before and c["rx_foreign"] >= 190
    finally:
        drv.close()
    _settle(lambda: not bus.enabled.any())
    assert not bus.enabled.any()


def test_directions_offsets_and_frames() -> None:
    cfg = CanConfig(
        interface="virtual",
        channel="unused",
        directions=("-1",),
        offsets=("0.5",),
        ranges=("12.5,45,18,500,5",),
    )
    drv = CanDriver(GO1, cfg)
    sent = []
    drv._tx = lambda mid, data: sent.append((mid, data))
    drv.bus = object()
    q = np.asarray(GO1.default_q)
    drv.send(JointCommand.position(q, 20.0, 0.5))
    r = MotorRange()
    assert [m for m, _ in sent] == list(range(1, 13))
    for j, (_, data) in enumerate(sent):
        p, v, kp, kd, t = unpack_command(data, r)
        assert abs(p - (-(q[j] - 0.5))) < 1e-3 and abs(kp - 20) < 0.2 and abs(kd - 0.5) < 0.01
    sent.clear()
    drv.send(JointCommand.damping(12, 3.0))  # PosStopF: position term off
    assert all(unpack_command(d, r)[2] == 0 for _, d in sent)
    drv.imu = NullImu()
    for j in range(12):
        drv._rx(
            can.Message(
                arbitration_id=0, data=pack_reply(j + 1, 1.0, 2.0, 3.0, r), is_extended_id=False
            )
        )
    drv.bus = type("B", (), {"recv": staticmethod(lambda timeout: None)})()
    s = drv.read()
    assert np.allclose(s.q, -1.0 + 0.5, atol=1e-3) and np.allclose(s.dq, -2.0, atol=0.02)
    assert np.allclose(s.tau_est, -3.0, atol=0.01)


def test_socketcan_needs_the_flag(tmp_path) -> None:
    pol = write_test_policy(tmp_path / "p.onnx")
    r = CliRunner().invoke(main, ["deploy", "--backend", "can", "--policy", pol])
    assert r.exit_code != 0 and "--i-am-next-to-a-real-robot" in r.output
