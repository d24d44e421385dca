"""Scheduled faults for the simulated robots: what a test injects into the readings.

A fault is a string `KIND@START[+DURATION][=ARG]`, times in seconds of robot time (ticks x dt):
  stop@2             the robot stops answering (for DURATION, default forever)
  nan@2=3            reading of joint 3 (default 0) becomes NaN
  button@2+0.2=B     remote buttons held (names joined by '+', e.g. L2+B), default 0.1 s
  joint@2=2:3.5      joint 2 reads 3.5 rad (default: 0.5 rad past its hard upper limit)
  power@2+0.012=3000 tau_est and dq read so that sum |tau dq| = 3000 W
`onsets[kind]` records the host time (perf_counter) of the first reading the fault touched.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .types import RobotState, button_mask

KINDS = ("stop", "nan", "button", "joint", "power")


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    start: float
    duration: float | None
    arg: str

    @classmethod
    def parse(cls, text: str) -> FaultSpec:
        try:
            head, _, arg = text.partition("=")
            kind, _, when = head.partition("@")
            start, _, dur = when.partition("+")
            spec = cls(kind.strip(), float(start), float(dur) if dur else None, arg.strip())
        except ValueError:
            raise ValueError(f"fault {text!r} is not KIND@START[+DURATION][=ARG]") from None
        if spec.kind not in KINDS:
            raise ValueError(f"unknown fault kind {spec.kind!r}; known: {', '.join(KINDS)}")
        return spec


class FaultInjector:
    """Applies the scheduled faults to each reading by robot tick."""

    def __init__(self, specs: tuple[str, ...] | list[str], dt: float, hard_q_max: np.ndarray):
        self.specs = [FaultSpec.parse(s) for s in specs]
        self.dt = dt
        self.hard_q_max = np.asarray(hard_q_max, dtype=np.float64)
        self.onsets: dict[str, float] = {}
        self.onset_ticks: dict[str, int] = {}

    def _active(self, f: FaultSpec, tick: int) -> bool:
        t0 = round(f.start / self.dt)
        if f.duration is None:
            end = None if f.kind in ("stop", "nan", "joint") else t0 + round(0.1 / self.dt)
        else:
            end = t0 + round(f.duration / self.dt)
        return tick >= t0 and (end is None or tick < end)

    def _mark(self, kind: str, tick: int) -> None:
        if kind not in self.onsets:
            self.onsets[kind] = time.perf_counter()
            self.onset_ticks[kind] = tick

    def silent(self, tick: int) -> bool:
        """True while a 'stop' fault keeps the robot from answering."""
        for f in self.specs:
            if f.kind == "stop" and self._active(f, tick):
                self._mark("stop", tick)
                return True
        return False

    def apply(self, tick: int, s: RobotState) -> RobotState:
        """The reading with every fault active at `tick` applied (in place)."""
        for f in self.specs:
            if f.kind == "stop" or not self._active(f, tick):
                continue
            if f.kind == "nan":
                s.q[int(f.arg or 0)] = np.nan
            elif f.kind == "button":
                s.buttons |= button_mask(tuple(f.arg.split("+")) if f.arg else ("B",))
            elif f.kind == "joint":
                j, _, val = f.arg.partition(":")
                j = int(j or 0)
                s.q[j] = float(val) if val else self.hard_q_max[j] + 0.5
            elif f.kind == "power":
                per = np.sqrt(float(f.arg or 3000.0) / len(s.q))
                s.tau_est[:] = per
                s.dq[:] = per
            self._mark(f.kind, tick)
        return s
