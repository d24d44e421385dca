"""The Go1 low-level UDP wire format (unitree_legged_sdk 3.8) in pure Python: SPEC §6.

LowCmd is 614 bytes and LowState 807 on the wire. Scaled integers are truncated toward zero as
C does (tau x256, Kp x32, Kd x16) and saturated to int16. The CRC is Unitree's crc32_core:
CRC-32/MPEG-2 over the packet's u32 words taken MSB first, i.e. over byte-swapped words; it is
computed here through zlib on bit-reflected bytes (about 100x faster than the bitwise loop).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

HEAD = b"\xfe\xef"
LEVEL_LOW = 0xFF
NUM_SLOTS = 20
LOWCMD_SIZE = 614
LOWSTATE_SIZE = 807
POLY = 0x04C11DB7

_HEADER = "2sBB2I2IH"  # head, levelFlag, frameReserve, SN[2], version[2], bandWidth
_MOTOR_CMD = "Bffhhh12x"  # mode, q, dq, tau*256, Kp*32, Kd*16, reserve
_MOTOR_STATE = "Bffhhffhb8x"  # mode, q, dq, ddq, tauEst*256, q_raw, dq_raw, ddq_raw, temp
_IMU = "4f3f3f3fb"  # quaternion, gyroscope, accelerometer, rpy, temperature
LOWCMD = struct.Struct("<" + _HEADER + _MOTOR_CMD * NUM_SLOTS + "B3s40sII")
LOWSTATE = struct.Struct("<" + _HEADER + _IMU + _MOTOR_STATE * NUM_SLOTS + "24s4h4hI40sII")
assert LOWCMD.size == LOWCMD_SIZE and LOWSTATE.size == LOWSTATE_SIZE
_NCMD, _NSTATE = 8 + 6 * NUM_SLOTS, 8 + 14 + 9 * NUM_SLOTS  # tuple index of the first bms field

_REFLECT = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_REMOTE = struct.Struct("<2sH5f")  # head, button bits, lx, rx, ry, L2, ly (+16 reserve)


def crc32_core(data: bytes) -> int:
    """Unitree's CRC over the (len/4 - 1) leading u32 words of a packet (SPEC §6)."""
    nwords = len(data) // 4 - 1
    words = np.frombuffer(data, dtype="<u4", count=nwords).byteswap().tobytes()
    r = zlib.crc32(words.translate(_REFLECT), 0) ^ 0xFFFFFFFF
    return int(f"{r:032b}"[::-1], 2)


def _i16(x: float) -> int:
    v = int(x)  # C truncation toward zero
    return -32768 if v < -32768 else 32767 if v > 32767 else v


@dataclass
class LowCmd:
    """A decoded LowCmd: per slot mode, q, dq, tau, kp, kd (the 20 slots, 12 used)."""

    mode: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    level: int = LEVEL_LOW
    bms_off: int = 0
    remote: bytes = bytes(40)


@dataclass
class LowState:
    """A decoded LowState (the fields the deploy path uses, per slot arrays of 20)."""

    quat: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    rpy: np.ndarray
    mode: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau_est: np.ndarray
    foot_force: np.ndarray
    foot_force_est: np.ndarray
    tick: int
    buttons: int = 0
    sticks: np.ndarray = field(default_factory=lambda: np.zeros(5))
    imu_temp: int = 0
    motor_temp: np.ndarray = field(default_factory=lambda: np.zeros(NUM_SLOTS))
    level: int = LEVEL_LOW


def _slots(x, n: int = NUM_SLOTS, fill: float = 0.0) -> list[float]:
    x = list(np.asarray(x, dtype=np.float64).ravel())
    return x + [fill] * (n - len(x))


def encode_lowcmd(
    mode, q, dq, tau, kp, kd, level: int = LEVEL_LOW, remote: bytes = bytes(40)
) -> bytes:
    """One LowCmd packet with its CRC. Arrays have up to 20 entries (12 for a Go1); the BMS
    'off' byte is always 0 (0xA5 would switch the battery off)."""
    vals: list = [HEAD, level, 0, 0, 0, 0, 0, 0]
    modes = [int(m) for m in np.asarray(mode).ravel()]
    modes += [0] * (NUM_SLOTS - len(modes))
    for i, (qi, dqi, ti, kpi, kdi) in enumerate(
        zip(_slots(q), _slots(dq), _slots(tau), _slots(kp), _slots(kd), strict=True)
    ):
        vals += [modes[i], qi, dqi, _i16(ti * 256.0), _i16(kpi * 32.0), _i16(kdi * 16.0)]
    vals += [0, bytes(3), bytes(remote)[:40].ljust(40, b"\0"), 0, 0]
    buf = bytearray(LOWCMD.pack(*vals))
    struct.pack_into("<I", buf, LOWCMD_SIZE - 4, crc32_core(bytes(buf)))
    return bytes(buf)


class DecodeError(ValueError):
    """A packet rejected by a decoder; `reason` is one of length, head, level, crc."""

    def __init__(self, reason: str, msg: str):
        super().__init__(msg)
        self.reason = reason


def _check(buf: bytes, size: int, what: str, level: int | None) -> None:
    if len(buf) != size:
        raise DecodeError("length", f"{what}: {len(buf)} bytes, expected {size}")
    if buf[:2] != HEAD:
        raise DecodeError("head", f"{what}: head {buf[:2].hex()}, expected feef")
    if level is not None and buf[2] != level:
        raise DecodeError("level", f"{what}: level flag 0x{buf[2]:02x}, expected 0x{level:02x}")
    want = struct.unpack_from("<I", buf, size - 4)[0]
    got = crc32_core(buf)
    if want != got:
        raise DecodeError("crc", f"{what}: crc 0x{want:08x}, computed 0x{got:08x}")


def decode_lowcmd(buf: bytes, level: int | None = LEVEL_LOW) -> LowCmd:
    """Parse and check a LowCmd (length, head, level flag, CRC); raises DecodeError."""
    _check(buf, LOWCMD_SIZE, "LowCmd", level)
    v = LOWCMD.unpack(buf)
    m = np.asarray(v[8:_NCMD], dtype=object).reshape(NUM_SLOTS, 6)
    return LowCmd(
        mode=m[:, 0].astype(np.uint8),
        q=m[:, 1].astype(np.float64),
        dq=m[:, 2].astype(np.float64),
        tau=m[:, 3].astype(np.float64) / 256.0,
        kp=m[:, 4].astype(np.float64) / 32.0,
        kd=m[:, 5].astype(np.float64) / 16.0,
        level=buf[2],
        bms_off=v[_NCMD],
        remote=v[_NCMD + 2],
    )


def encode_remote(buttons: int = 0, sticks=(0.0, 0.0, 0.0, 0.0, 0.0)) -> bytes:
    """The 40-byte wirelessRemote block: u16 button bits at +2, floats lx rx ry L2 ly at +4."""
    return _REMOTE.pack(b"\0\0", buttons & 0xFFFF, *[float(s) for s in sticks]).ljust(40, b"\0")


def decode_remote(raw: bytes) -> tuple[int, np.ndarray]:
    """(button bits, sticks[5]) from the 40-byte wirelessRemote block."""
    _, buttons, *sticks = _REMOTE.unpack_from(raw, 0)
    return buttons, np.asarray(sticks, dtype=np.float64)


def encode_lowstate(
    q, dq, tau_est, quat, gyro, acc, foot_force, tick: int, mode=None, rpy=(0.0, 0.0, 0.0),
    remote: bytes = bytes(40), level: int = LEVEL_LOW, foot_force_est=None,
) -> bytes:  # fmt: skip
    """One LowState packet with its CRC (used by the fake robot and the tests)."""
    vals: list = [HEAD, level, 0, 0, 0, 0, 0, 0]
    vals += _slots(quat, 4) + _slots(gyro, 3) + _slots(acc, 3) + _slots(rpy, 3) + [30]
    modes = [int(m) for m in np.asarray(mode if mode is not None else [0x0A] * 12).ravel()]
    modes += [0] * (NUM_SLOTS - len(modes))
    for i, (qi, dqi, ti) in enumerate(zip(_slots(q), _slots(dq), _slots(tau_est), strict=True)):
        vals += [modes[i], qi, dqi, 0, _i16(ti * 256.0), qi, dqi, 0, 30]
    ff = [_i16(round(f)) for f in _slots(foot_force, 4)]
    ffe = ff if foot_force_est is None else [_i16(round(f)) for f in _slots(foot_force_est, 4)]
    vals += [bytes(24), *ff, *ffe, int(tick) & 0xFFFFFFFF, bytes(remote)[:40].ljust(40, b"\0")]
    vals += [0, 0]
    buf = bytearray(LOWSTATE.pack(*vals))
    struct.pack_into("<I", buf, LOWSTATE_SIZE - 4, crc32_core(bytes(buf)))
    return bytes(buf)


def decode_lowstate(buf: bytes, level: int | None = LEVEL_LOW) -> LowState:
    """Parse and check a LowState (length, head, level flag, CRC); raises DecodeError."""
    _check(buf, LOWSTATE_SIZE, "LowState", level)
    v = LOWSTATE.unpack(buf)
    imu = np.asarray(v[8:21], dtype=np.float64)
    ms = np.asarray(v[22:_NSTATE], dtype=np.float64).reshape(NUM_SLOTS, 9)
    rest = v[_NSTATE:]
    buttons, sticks = decode_remote(rest[10])
    return LowState(
        quat=imu[0:4],
        gyro=imu[4:7],
        acc=imu[7:10],
        rpy=imu[10:13],
        imu_temp=int(v[21]),
        mode=ms[:, 0].astype(np.uint8),
        q=ms[:, 1].copy(),
        dq=ms[:, 2].copy(),
        tau_est=ms[:, 4] / 256.0,
        motor_temp=ms[:, 8].copy(),
        foot_force=np.asarray(rest[1:5], dtype=np.float64),
        foot_force_est=np.asarray(rest[5:9], dtype=np.float64),
        tick=int(rest[9]),
        buttons=buttons,
        sticks=sticks,
        level=buf[2],
    )
