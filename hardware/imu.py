"""IMU sources for backends whose motors carry no IMU (the CAN backend).

An `ImuSource` returns the orientation (w x y z), gyro and accelerometer in the body frame.
Sources are chosen by name: 'null' (level and still: for bench tests without an IMU) or any
name registered with `register_imu` (the fake motor bus registers 'fake:<channel>').
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class ImuReading:
    quat: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray


class ImuSource:
    """Interface: read() -> ImuReading | None (None: no fresh reading)."""

    def read(self) -> ImuReading | None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class NullImu(ImuSource):
    """A level, still robot: identity orientation, zero rate, +g on z."""

    def read(self) -> ImuReading:
        return ImuReading(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 9.81]))


_REGISTRY: dict[str, Callable[[], ImuSource]] = {"null": NullImu}


def register_imu(name: str, factory: Callable[[], ImuSource]) -> None:
    _REGISTRY[name] = factory


def unregister_imu(name: str) -> None:
    _REGISTRY.pop(name, None)


def make_imu(name: str) -> ImuSource:
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise ValueError(f"unknown IMU source {name!r}; known: {', '.join(_REGISTRY)}") from None
