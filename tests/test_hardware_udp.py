"""The udp backend against `s2r fake-robot` on loopback, end to end, and its reject counters."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time

import numpy as np
from click.testing import CliRunner
from hardware_testutil import deploy_policy, write_test_policy

from hardware.cli import main
from hardware.driver import make_driver
from hardware.fake_robot import FakeUdpRobot
from hardware.go1_wire import encode_lowcmd
from hardware.log import read_log
from hardware.safety import SafetyState
from s2r.robots import GO1


def _start_fake(*opts: str) -> tuple[subprocess.Popen, int]:
    cmd = [
        sys.executable,
        "-m",
        "hardware.cli",
        "fake-robot",
        "--protocol",
        "udp",
        "--port",
        "0",
        *opts,
    ]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = p.stdout.readline()
    m = re.search(r"127\.0\.0\.1:(\d+)", line)
    assert m, line
    return p, int(m.group(1))


def _stop_fake(p: subprocess.Popen) -> dict:
    p.terminate()
    out, _ = p.communicate(timeout=10)
    assert p.returncode == 0, out
    return json.loads(out.strip().splitlines()[-1].split(": ", 1)[1])


def test_deploy_udp_against_fake_robot_process(tmp_path) -> None:
    pol = deploy_policy(tmp_path)
    fake, port = _start_fake()
    try:
        garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # counted, never crash it
        rng = np.random.default_rng(0)
        good = encode_lowcmd([0] * 12, *np.zeros((5, 12)))
        for i in range(40):
            pkt = rng.integers(0, 256, int(rng.integers(1, 900)), dtype=np.uint8).tobytes()
            if i % 4 == 0:
                pkt = good[:-1] + bytes([good[-1] ^ 0xFF])  # right size, bad CRC
            garbage.sendto(pkt, ("127.0.0.1", port))
        garbage.close()
        d = tmp_path / "log"
        cmd = [
            "s2r",
            "deploy",
            "--backend",
            "udp",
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
            # the fake robot is a normal-priority process beside a real-time loop on 2 cores:
            # a loaded machine can hold it past 10 ms (the 10 ms watchdog is timed on the mock)
            "--state-timeout",
            "0.05",
            "--json",
            "-o",
            "robot_ip=127.0.0.1",
            "-o",
            f"robot_port={port}",
            "-o",
            "local_port=0",
        ]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        print("\n" + out.stdout)
        assert out.returncode == 0, out.stdout + out.stderr
        res = json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        counters = _stop_fake(fake)
    assert res["reason"] == "duration" and res["timing"]["policy_overruns"] == 0
    assert res["counters"]["rx"] > 0.9 * res["counters"]["tx"]
    assert sum(v for k, v in res["counters"].items() if k.startswith("rx_bad")) == 0
    assert sum(v for k, v in counters.items() if k.startswith("rx_bad")) == 40
    assert counters["rx_bad_crc"] >= 10 and counters["rx_bad_length"] > 0
    log = read_log(d)
    assert not log.truncated and log.meta["backend"]["name"] == "udp"
    assert 49 <= len(log.policy["t"]) <= 51
    pol_rows = log.ticks["safety_state"] == SafetyState.POLICY
    assert log.ticks["fresh"][pol_rows].mean() > 0.8
    assert np.abs(log.ticks["q"][pol_rows] - np.asarray(GO1.default_q)).max() < 1.0  # it stands


def test_udp_driver_counts_rejects_and_stale(tmp_path) -> None:
    fake = FakeUdpRobot(GO1, 0).start()
    d = make_driver("udp", GO1, robot_ip="127.0.0.1", robot_port=fake.port, local_port=0)
    try:
        d.connect()
        time.sleep(0.05)
        d.read(), d.read()  # the first state and any answer still in flight
        me = d.sock.getsockname()
        rng = np.random.default_rng(3)
        for i in range(30):  # from the robot's own address: decoded and rejected by reason
            n = [807, 807, int(rng.integers(1, 1200))][i % 3]
            pkt = bytearray(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            if i % 3 == 1:
                pkt[0:3] = b"\xfe\xef\xff"
            fake.sock.sendto(bytes(pkt), me)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.sendto(b"x" * 807, me)  # a stranger
        other.close()
        time.sleep(0.05)
        assert d.read() is None  # nothing valid arrived
        c = d.counters()
        assert c["rx_bad_length"] + c["rx_bad_head"] + c["rx_bad_crc"] == 30
        assert c["rx_bad_crc"] >= 10 and c["rx_bad_source"] == 1
    finally:
        d.close()
        fake.stop()


def test_real_address_needs_the_flag(tmp_path) -> None:
    pol = write_test_policy(tmp_path / "p.onnx")
    r = CliRunner().invoke(
        main, ["deploy", "--backend", "udp", "--policy", pol, "-o", "robot_ip=192.168.123.10"]
    )
    assert r.exit_code != 0 and "--i-am-next-to-a-real-robot" in r.output
    assert not (tmp_path / "deploy_logs").exists()


def test_fake_robot_refuses_non_loopback() -> None:
    r = CliRunner().invoke(main, ["fake-robot", "--host", "0.0.0.0", "--port", "0"])
    assert r.exit_code != 0 and "loopback" in r.output
