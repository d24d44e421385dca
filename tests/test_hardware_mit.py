"""MIT motor CAN frames (SPEC §7)."""

from __future__ import annotations

import numpy as np
import pytest

from hardware import mit


def test_spec_example_all_zeros() -> None:
    frame = mit.pack_command(0, 0, 0, 0, 0, mit.MotorRange(12.5, 45, 18, 500, 5))
    assert frame == bytes.fromhex("7FFF7FF0000007FF")


def test_bit_packing_and_clamping() -> None:
    r = mit.MotorRange()
    top = mit.pack_command(99, 99, 999, 99, 99, r)  # clamped to the top of every range
    assert top == bytes.fromhex("FFFFFFFFFFFFFFFF")
    bottom = mit.pack_command(-99, -99, -1, -1, -99, r)
    assert bottom == bytes(8)
    # kp 500 alone sets bits 11..0 of the kp field: byte 3 low nibble and byte 4
    f = mit.pack_command(-12.5, -45, 500, 0, -18, r)
    assert f == bytes.fromhex("0000000FFF000000")


def test_roundtrip_within_one_step() -> None:
    r = mit.MotorRange(12.5, 45, 18, 500, 5)
    rng = np.random.default_rng(0)
    for _ in range(200):
        p, v, t = rng.uniform(-12, 12), rng.uniform(-44, 44), rng.uniform(-17, 17)
        kp, kd = rng.uniform(0, 500), rng.uniform(0, 5)
        got = mit.unpack_command(mit.pack_command(p, v, kp, kd, t, r), r)
        steps = (25 / 65535, 90 / 4095, 500 / 4095, 5 / 4095, 36 / 4095)
        for x, y, s in zip((p, v, kp, kd, t), got, steps, strict=True):
            assert y <= x + 1e-9 and x - y <= s + 1e-9  # truncation: never above, < 1 step
        mid, p2, v2, t2 = mit.unpack_reply(mit.pack_reply(7, p, v, t, r), r)
        assert mid == 7 and abs(p2 - p) <= 25 / 65535 and abs(v2 - v) <= 90 / 4095


def test_special_frames() -> None:
    assert mit.ENTER_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFC")
    assert mit.EXIT_MOTOR_MODE.hex() == "fffffffffffffffd"
    assert mit.SET_ZERO.hex() == "fffffffffffffffe"
    with pytest.raises(mit.FrameError):
        mit.unpack_command(mit.ENTER_MOTOR_MODE, mit.MotorRange())


def test_random_bytes_never_crash() -> None:
    rng = np.random.default_rng(2)
    r = mit.MotorRange()
    bad = 0
    for _ in range(2000):
        data = rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes()
        for fn in (mit.unpack_command, mit.unpack_reply):
            try:
                fn(data, r)
            except mit.FrameError:
                bad += 1
    assert bad > 0
