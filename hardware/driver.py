"""The driver interface and the backend registry (python-can style: backends chosen by name).

A backend is a `Driver` subclass in its own module with a config dataclass; `make_driver(name,
robot, **options)` imports it lazily, so the mock's MuJoCo is never loaded for a real robot.
"""

from __future__ import annotations

import dataclasses
import importlib
from abc import ABC, abstractmethod
from typing import Any

from s2r.robots import RobotSpec

from .types import JointCommand, RobotState

# name -> "module:Class"; the class has a `Config` dataclass attribute
BACKENDS: dict[str, str] = {
    "mock": "hardware.mock:MockDriver",
    "udp": "hardware.udp:UdpDriver",
    "can": "hardware.canbus:CanDriver",
}


class DriverError(RuntimeError):
    """A backend could not connect, or was used in a way that is refused."""


class Driver(ABC):
    """One robot behind one link. Use as a context manager or call connect()/close()."""

    name = "driver"
    dt = 0.002  # the rate the backend is meant to be driven at (500 Hz)

    def __init__(self, robot: RobotSpec, config: Any):
        self.robot = robot
        self.config = config

    @property
    def is_real(self) -> bool:
        """True when commands may move a physical robot (guarded by an explicit CLI flag)."""
        return False

    @abstractmethod
    def connect(self) -> None:
        """Open the link; afterwards read() and send() may be called."""

    @abstractmethod
    def read(self) -> RobotState | None:
        """The newest state received since the last call, or None (nothing fresh). Never blocks
        longer than a fraction of a tick."""

    @abstractmethod
    def send(self, cmd: JointCommand) -> None:
        """Send one command for all joints."""

    @abstractmethod
    def close(self) -> None:
        """Close the link. Safe to call twice."""

    def counters(self) -> dict[str, int]:
        """Link statistics (packets sent, received, rejected by reason)."""
        return {}

    def config_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self.config) if dataclasses.is_dataclass(self.config) else {}

    def __enter__(self) -> Driver:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def backend_class(name: str) -> type[Driver]:
    """The Driver class of a backend name."""
    try:
        target = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(BACKENDS)}") from None
    mod, cls = target.split(":")
    return getattr(importlib.import_module(mod), cls)


def make_config(cls: type[Driver], options: dict[str, Any]) -> Any:
    """Build a backend's Config from options; string values are converted to the field type."""
    cfg_cls = cls.Config  # type: ignore[attr-defined]
    known = {f.name: f for f in dataclasses.fields(cfg_cls)}
    kw = {}
    for key, value in options.items():
        if key not in known:
            raise ValueError(
                f"backend {cls.name!r} has no option {key!r}; options: {', '.join(known)}"
            )
        default = getattr(cfg_cls(), key)
        kw[key] = _convert(value, default) if isinstance(value, str) else value
    return cfg_cls(**kw)


def _convert(value: str, default: Any) -> Any:
    if isinstance(default, bool):
        return value.lower() in ("1", "true", "yes", "on")
    if isinstance(default, int):
        return int(value, 0)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, tuple):
        return tuple(v for v in value.split(";") if v) if value else ()
    return value


def parse_options(pairs: tuple[str, ...] | list[str]) -> dict[str, str]:
    """['a=1', 'b=x'] -> {'a': '1', 'b': 'x'}; a repeated tuple option is joined with ';'."""
    out: dict[str, str] = {}
    for p in pairs:
        if "=" not in p:
            raise ValueError(f"backend option {p!r} is not KEY=VALUE")
        k, v = p.split("=", 1)
        out[k] = f"{out[k]};{v}" if k in out else v
    return out


def make_driver(name: str, robot: RobotSpec, **options: Any) -> Driver:
    """A backend by name with its options, not yet connected."""
    cls = backend_class(name)
    return cls(robot, make_config(cls, options))
