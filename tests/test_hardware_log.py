"""Deployment log: round trip, cut-short files, crash mid-run, clear errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hardware_testutil import write_test_policy

from hardware.log import DeployLogError, DeployLogWriter, policy_columns, read_log, tick_columns


def _write(d, rows: int = 20, close: bool = True):
    cols = tick_columns(12, 4, truth=True)
    w = DeployLogWriter(d, {"robot": "go1"}, cols, policy_columns(420, 12))
    rng = np.random.default_rng(0)
    data = []
    for k in range(rows):
        vals = [k * 0.002, k, 3, 0, 1] + [rng.normal(size=n) for _, n in cols[5:]]
        data.append(vals)
        w.tick_row(vals)
        if k % 10 == 0:
            w.policy_row([k * 0.002, k, rng.normal(size=420), rng.normal(size=12), [1, 0, 0], 99.5])
    if close:
        w.close(end={"reason": "duration"})
    else:
        w.flush()
    return data


def test_roundtrip(tmp_path) -> None:
    data = _write(tmp_path)
    log = read_log(tmp_path)
    assert not log.truncated and log.warnings == [] and log.num_ticks == 20
    assert log.meta["format"] == "s2r-deploy-log" and log.meta["complete"]
    assert log.ticks["q"].shape == (20, 12) and log.ticks["base_quat"].shape == (20, 4)
    assert log.ticks["tick"].dtype == np.int64 and (log.ticks["tick"] == np.arange(20)).all()
    np.testing.assert_allclose(log.ticks["q"][7], data[7][5], rtol=1e-6)
    np.testing.assert_allclose(log.ticks["tau_ff"][3], data[3][-3], rtol=1e-6, atol=1e-30)
    assert log.policy["obs"].shape == (2, 420) and log.policy["latency_us"][0] == 99.5


def test_incomplete_last_line_and_no_end_record(tmp_path) -> None:
    _write(tmp_path, close=False)
    with open(tmp_path / "ticks.csv", "a") as f:
        f.write("0.5,250,3,0,1,0.1,0.2")  # the crash hit mid-row
    log = read_log(tmp_path)
    assert log.truncated and log.num_ticks == 20
    assert any("incomplete last line" in w for w in log.warnings)
    assert any("did not finish" in w for w in log.warnings)


def test_malformed_row_reads_up_to_it(tmp_path) -> None:
    _write(tmp_path)
    lines = (tmp_path / "ticks.csv").read_text().split("\n")
    lines[6] = lines[6].replace(",", ",x", 1)
    (tmp_path / "ticks.csv").write_text("\n".join(lines))
    log = read_log(tmp_path)
    assert log.truncated and log.num_ticks == 5 and "malformed row 6" in log.warnings[0]


def test_missing_or_corrupt_meta(tmp_path) -> None:
    with pytest.raises(DeployLogError, match="meta.json is missing"):
        read_log(tmp_path)
    _write(tmp_path)
    (tmp_path / "meta.json").write_text('{"format": "s2r-deploy-log", "vers')
    with pytest.raises(DeployLogError, match="corrupt"):
        read_log(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DeployLogError, match="not an"):
        read_log(tmp_path)


def test_crash_mid_run_loses_at_most_a_second(tmp_path) -> None:
    pol = write_test_policy(tmp_path / "p.onnx")
    d = tmp_path / "log"
    cmd = [
        sys.executable,
        "-m",
        "hardware.cli",
        "deploy",
        "--backend",
        "mock",
        "--policy",
        pol,
        "--duration",
        "30",
        "--log",
        str(d),
        "--standup-ticks",
        "100",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 30
        while time.time() < deadline:
            meta = d / "meta.json"
            if meta.is_file() and "t0_unix" in meta.read_text():
                break
            time.sleep(0.05)
        t0 = json.loads((d / "meta.json").read_text())["t0_unix"]
        stale = []
        for _ in range(8):  # the newest row on disk is never more than a second old
            time.sleep(0.23)
            rows = (d / "ticks.csv").read_text().split("\n")
            complete = [r for r in rows[1:-1] if r]
            last_t = float(complete[-1].split(",")[0]) if complete else 0.0
            stale.append(time.time() - t0 - last_t)
        os.kill(proc.pid, signal.SIGKILL)
        t_kill = time.time()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert max(stale) <= 1.0, stale
    log = read_log(d)
    assert log.truncated and any("did not finish" in w for w in log.warnings)
    ticks = log.ticks["tick"]
    assert (np.diff(ticks) == 1).all() and ticks[0] == 0
    assert t_kill - t0 - log.ticks["t"][-1] <= 1.0
    assert len(log.policy["t"]) >= 1


def test_ctrl_c_is_an_estop_with_a_clean_exit(tmp_path) -> None:
    pol = write_test_policy(tmp_path / "p.onnx")
    d = tmp_path / "log"
    cmd = [
        sys.executable,
        "-m",
        "hardware.cli",
        "deploy",
        "--backend",
        "mock",
        "--policy",
        pol,
        "--duration",
        "30",
        "--log",
        str(d),
        "--standup-ticks",
        "100",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.time() + 30
        while time.time() < deadline and not (
            (d / "meta.json").is_file() and "t0_unix" in (d / "meta.json").read_text()
        ):
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "end: estop (ESTOP_SIGNAL: SIGINT)" in out and "jitter p50" in out
    log = read_log(d)
    assert not log.truncated and log.meta["end"]["reason"] == "estop"
    assert log.meta["end"]["time_to_damping_s"] < 0.003
    est = log.ticks["safety_state"] == 5
    assert est[-1] and (log.ticks["kp"][est] == 0).all()
