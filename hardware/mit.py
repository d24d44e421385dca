"""The MIT (mini cheetah) motor CAN protocol: SPEC §7. Pure functions on 8-byte payloads.

Command: p 16 bits, v 12, Kp 12, Kd 12, tau 12, big-endian bit packing, each value clamped to
its range then mapped x -> int((x - lo)(2^bits - 1)/(hi - lo)). Reply: [id][p16][v12][i12].
Ranges differ per motor and firmware, so every function takes a `MotorRange`.
"""

from __future__ import annotations

from dataclasses import dataclass

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
SPECIAL = {ENTER_MOTOR_MODE: "enter", EXIT_MOTOR_MODE: "exit", SET_ZERO: "zero"}


@dataclass(frozen=True)
class MotorRange:
    """Value ranges of one motor's firmware (defaults: the SPEC example, mini-cheetah style)."""

    p_max: float = 12.5
    v_max: float = 45.0
    t_max: float = 18.0
    kp_max: float = 500.0
    kd_max: float = 5.0


class FrameError(ValueError):
    """A CAN payload that is not a valid MIT frame."""


def float_to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """Clamp to [lo, hi] and scale to an unsigned int of `bits` bits (truncating)."""
    x = lo if x < lo else hi if x > hi else x
    return int((x - lo) * ((1 << bits) - 1) / (hi - lo))


def uint_to_float(u: int, lo: float, hi: float, bits: int) -> float:
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def pack_command(p: float, v: float, kp: float, kd: float, t: float, r: MotorRange) -> bytes:
    """The 8-byte command payload."""
    pi = float_to_uint(p, -r.p_max, r.p_max, 16)
    vi = float_to_uint(v, -r.v_max, r.v_max, 12)
    kpi = float_to_uint(kp, 0.0, r.kp_max, 12)
    kdi = float_to_uint(kd, 0.0, r.kd_max, 12)
    ti = float_to_uint(t, -r.t_max, r.t_max, 12)
    return bytes(
        [
            pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (kpi >> 8), kpi & 0xFF,
            kdi >> 4, ((kdi & 0xF) << 4) | (ti >> 8), ti & 0xFF,
        ]
    )  # fmt: skip


def unpack_command(data: bytes, r: MotorRange) -> tuple[float, float, float, float, float]:
    """(p, v, kp, kd, t) of a command payload; raises FrameError on a special or short one."""
    if len(data) != 8:
        raise FrameError(f"command of {len(data)} bytes, expected 8")
    if bytes(data) in SPECIAL:
        raise FrameError(f"special frame {SPECIAL[bytes(data)]!r}, not a command")
    d = data
    pi = (d[0] << 8) | d[1]
    vi = (d[2] << 4) | (d[3] >> 4)
    kpi = ((d[3] & 0xF) << 8) | d[4]
    kdi = (d[5] << 4) | (d[6] >> 4)
    ti = ((d[6] & 0xF) << 8) | d[7]
    return (
        uint_to_float(pi, -r.p_max, r.p_max, 16),
        uint_to_float(vi, -r.v_max, r.v_max, 12),
        uint_to_float(kpi, 0.0, r.kp_max, 12),
        uint_to_float(kdi, 0.0, r.kd_max, 12),
        uint_to_float(ti, -r.t_max, r.t_max, 12),
    )


def pack_reply(motor_id: int, p: float, v: float, t: float, r: MotorRange) -> bytes:
    """The 6-byte reply [id][p16][v12][i12] (the torque/current field uses the T range)."""
    pi = float_to_uint(p, -r.p_max, r.p_max, 16)
    vi = float_to_uint(v, -r.v_max, r.v_max, 12)
    ti = float_to_uint(t, -r.t_max, r.t_max, 12)
    return bytes([motor_id & 0xFF, pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (ti >> 8),
                  ti & 0xFF])  # fmt: skip


def unpack_reply(data: bytes, r: MotorRange) -> tuple[int, float, float, float]:
    """(motor id, p, v, t) of a reply; 6 bytes, or more when the firmware appends Vbus."""
    if len(data) < 6:
        raise FrameError(f"reply of {len(data)} bytes, expected at least 6")
    d = data
    pi = (d[1] << 8) | d[2]
    vi = (d[3] << 4) | (d[4] >> 4)
    ti = ((d[4] & 0xF) << 8) | d[5]
    return (
        d[0],
        uint_to_float(pi, -r.p_max, r.p_max, 16),
        uint_to_float(vi, -r.v_max, r.v_max, 12),
        uint_to_float(ti, -r.t_max, r.t_max, 12),
    )
