"""Go1 UDP wire format: layout, scaling, CRC (SPEC §6) and robustness of the decoders."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from hardware import go1_wire as w


def spec_crc(packet: bytes) -> int:
    """Straight from SPEC §6: start 0xFFFFFFFF; over the packet's little-endian u32 words,
    (length/4 - 1) of them, each bit MSB first: shift left, xor 0x04C11DB7 when the top bit
    was set, xor 0x04C11DB7 again when the data bit is set. No reflection, no final xor."""
    crc = 0xFFFFFFFF
    for i in range(len(packet) // 4 - 1):
        word = struct.unpack_from("<I", packet, 4 * i)[0]
        for bit in range(31, -1, -1):
            top = crc & 0x80000000
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= 0x04C11DB7
            if (word >> bit) & 1:
                crc ^= 0x04C11DB7
    return crc


def _cmd(**kw) -> bytes:
    z = np.zeros(12)
    args = dict(mode=[0x0A] * 12, q=z, dq=z, tau=z, kp=z, kd=z)
    args.update(kw)
    return w.encode_lowcmd(**args)


def test_sizes() -> None:
    assert w.LOWCMD.size == 614 and w.LOWSTATE.size == 807
    assert len(_cmd()) == 614
    s = w.encode_lowstate(
        np.zeros(12), np.zeros(12), np.zeros(12), [1, 0, 0, 0], [0] * 3, [0] * 3, [0] * 4, 0
    )
    assert len(s) == 807


@pytest.mark.parametrize("size", [614, 807, 8, 12])
def test_crc_matches_spec_bitwise_and_is_not_zlib(size: int) -> None:
    rng = np.random.default_rng(size)
    for _ in range(20):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        assert w.crc32_core(data) == spec_crc(data)
        assert w.crc32_core(data) != zlib.crc32(data)


def test_crc_golden_vectors() -> None:
    # values of the SPEC-wording implementation above, frozen
    assert spec_crc(bytes(8)) == w.crc32_core(bytes(8)) == 0xC704DD7B
    assert spec_crc(b"\x01\x00\x00\x00" + bytes(4)) == w.crc32_core(b"\x01\x00\x00\x00" + bytes(4))
    pkt = _cmd()
    assert struct.unpack_from("<I", pkt, 610)[0] == spec_crc(pkt)
    assert spec_crc(pkt) == 0x7F225EDA


def test_lowcmd_layout_and_truncation_toward_zero() -> None:
    q = np.arange(12) * 0.1 - 0.5
    tau = np.array([1.999, -1.999, 200.0, -200.0, 0.00390625, -0.0039, 0, 0, 0, 0, 0, 0])
    kp = np.array([20.03, 0.03124, -0.9, 2000.0] + [20.0] * 8)
    kd = np.array([0.53, 0.0624, 5.0, -0.06] + [0.5] * 8)
    pkt = _cmd(q=q, dq=-q, tau=tau, kp=kp, kd=kd)
    assert pkt[0:2] == b"\xfe\xef" and pkt[2] == 0xFF
    slot = struct.Struct("<Bffhhh12x")
    m0 = slot.unpack_from(pkt, 22)
    assert m0[0] == 0x0A and m0[1] == pytest.approx(-0.5) and m0[2] == pytest.approx(0.5)
    taus = [slot.unpack_from(pkt, 22 + 27 * i)[3] for i in range(6)]
    assert taus == [511, -511, 32767, -32768, 1, 0]  # x256, truncated toward zero, saturated
    kps = [slot.unpack_from(pkt, 22 + 27 * i)[4] for i in range(4)]
    assert kps == [640, 0, -28, 32767]  # x32: 640.96 -> 640, 0.999 -> 0, -28.8 -> -28
    kds = [slot.unpack_from(pkt, 22 + 27 * i)[5] for i in range(4)]
    assert kds == [8, 0, 80, 0]  # x16: 8.48 -> 8, 0.998 -> 0, -0.96 -> 0
    for i in range(12, 20):  # unused slots are zero
        assert slot.unpack_from(pkt, 22 + 27 * i) == (0, 0.0, 0.0, 0, 0, 0)
    assert pkt[562] == 0  # BMS off byte: never 0xA5
    d = w.decode_lowcmd(pkt)
    assert d.tau[0] == 511 / 256 and d.kp[0] == 20.0 and d.kd[0] == 0.5
    assert np.allclose(d.q[:12], q.astype(np.float32))


def test_lowstate_layout_roundtrip() -> None:
    rng = np.random.default_rng(0)
    q, dq, tau = rng.normal(size=(3, 12))
    quat = np.array([0.9, 0.1, -0.2, 0.3])
    remote = w.encode_remote(0b1000000100, [0.5, -0.25, 0.125, 1.0, -1.0])
    pkt = w.encode_lowstate(
        q, dq, tau, quat, [1, 2, 3], [4, 5, 6], [10, 20, 30, 40.6], 123456, remote=remote
    )
    assert struct.unpack_from("<4f", pkt, 22) == pytest.approx(tuple(quat), rel=1e-6)
    assert struct.unpack_from("<B", pkt, 75)[0] == 0x0A
    assert struct.unpack_from("<f", pkt, 76)[0] == pytest.approx(q[0], rel=1e-6)
    assert struct.unpack_from("<h", pkt, 75 + 11)[0] == int(tau[0] * 256)
    assert struct.unpack_from("<4h", pkt, 739) == (10, 20, 30, 41)
    assert struct.unpack_from("<I", pkt, 755)[0] == 123456
    assert struct.unpack_from("<H", pkt, 759 + 2)[0] == 0b1000000100
    assert struct.unpack_from("<5f", pkt, 759 + 4) == (0.5, -0.25, 0.125, 1.0, -1.0)
    assert struct.unpack_from("<I", pkt, 803)[0] == spec_crc(pkt)
    s = w.decode_lowstate(pkt)
    assert np.allclose(s.q[:12], q, atol=1e-6) and np.allclose(s.dq[:12], dq, atol=1e-6)
    assert np.allclose(s.tau_est[:12], np.trunc(tau * 256) / 256)
    assert s.tick == 123456 and s.buttons == 0b1000000100
    assert np.allclose(s.gyro, [1, 2, 3]) and np.allclose(s.acc, [4, 5, 6])


def test_rejects_by_reason() -> None:
    good = _cmd()
    cases = {
        "length": good[:-1],
        "head": b"\xfe\xee" + good[2:],
        "level": good[:2] + b"\xee" + good[3:],
        "crc": good[:100] + bytes([good[100] ^ 1]) + good[101:],
    }
    for reason, pkt in cases.items():
        with pytest.raises(w.DecodeError) as e:
            w.decode_lowcmd(pkt)
        assert e.value.reason == reason


def test_random_bytes_never_crash_decoders() -> None:
    rng = np.random.default_rng(1)
    reasons = {"length": 0, "head": 0, "level": 0, "crc": 0}
    for i in range(3000):
        size = [614, 807, int(rng.integers(0, 1000))][i % 3]
        data = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        if i % 2 and size >= 3:  # a plausible header: reach the level and CRC checks
            data[0:2] = b"\xfe\xef"
            if i % 4 == 1:
                data[2] = 0xFF
        for dec in (w.decode_lowcmd, w.decode_lowstate):
            try:
                dec(bytes(data))
            except w.DecodeError as e:
                reasons[e.reason] += 1
            else:  # pragma: no cover - a random packet with a valid CRC
                raise AssertionError("random bytes accepted")
    assert all(v > 0 for v in reasons.values()), reasons
