"""Loop timing: a hybrid sleep/spin ticker on time.perf_counter and jitter statistics.

The ticker sleeps until `spin_s` before each deadline, then spins on perf_counter, so a tick
starts within a few microseconds of its deadline unless the OS is late waking it by more than
`spin_s`. Deadlines are absolute (no drift); a tick more than one period late resynchronises
and counts as missed. Jitter = tick start - deadline.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time

import numpy as np


def reduce_timer_slack() -> bool:
    """Ask Linux for 1 ns timer slack (default 50 us) so sleeps wake on time. Best effort."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        return libc.prctl(29, 1, 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except OSError:
        return False


class Ticker:
    """Fixed-rate deadlines with a hybrid wait."""

    def __init__(self, period: float, spin_s: float = 0.0006, capacity: int = 1 << 16):
        self.period = period
        self.spin_s = spin_s
        self.k = 0
        self.t0 = 0.0
        self.missed = 0
        self.late = np.zeros(capacity)
        self.n = 0

    def start(self, t0: float | None = None) -> None:
        self.t0 = time.perf_counter() if t0 is None else t0
        self.k = 0

    def wait(self) -> float:
        """Block until the next deadline; returns the start time of the tick."""
        self.k += 1
        deadline = self.t0 + self.k * self.period
        now = time.perf_counter()
        if deadline - now > self.spin_s:
            time.sleep(deadline - now - self.spin_s)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        late = now - deadline
        if late > self.period:  # resync: these ticks are lost
            skipped = int(late // self.period)
            self.missed += skipped
            self.t0 += skipped * self.period
        self._record(late)
        return now

    def _record(self, late: float) -> None:
        if self.n == len(self.late):
            self.late = np.concatenate([self.late, np.zeros(len(self.late))])
        self.late[self.n] = late
        self.n += 1

    def stats(self) -> dict[str, float]:
        """Jitter p50/p99/max in microseconds and the missed tick count."""
        x = self.late[: self.n] * 1e6
        if len(x) == 0:
            return {"ticks": 0, "jitter_p50_us": 0.0, "jitter_p99_us": 0.0, "jitter_max_us": 0.0,
                    "missed_ticks": self.missed}  # fmt: skip
        return {
            "ticks": int(len(x)),
            "jitter_p50_us": float(np.percentile(x, 50)),
            "jitter_p99_us": float(np.percentile(x, 99)),
            "jitter_max_us": float(x.max()),
            "missed_ticks": int(self.missed),
        }


class Priority:
    """Raise the calling thread's scheduling priority; `restore()` puts the old one back.

    mode 'auto': SCHED_FIFO at `rt_priority` (root or CAP_SYS_NICE), else nice -10, else
    nothing; 'off': leave it. The loop sleeps most of each tick, so a real-time loop takes
    about a fifth of one core; Linux's RT throttling (95%) bounds a runaway one.
    """

    def __init__(self, mode: str = "auto", rt_priority: int = 50):
        self.mode, self.rt = mode, rt_priority
        self.got = "normal"
        self._old: tuple | None = None
        self._old_nice: int | None = None

    def raise_(self) -> str:
        if self.mode == "off" or not hasattr(os, "sched_setscheduler"):
            return self.got
        try:
            self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt))
            self.got = f"SCHED_FIFO {self.rt}"
            return self.got
        except (PermissionError, OSError):
            self._old = None
        try:
            tid = threading.get_native_id()
            self._old_nice = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, -10)
            self.got = "nice -10"
        except (PermissionError, OSError):
            self._old_nice = None
        return self.got

    def restore(self) -> None:
        try:
            if self._old is not None:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            if self._old_nice is not None:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self._old_nice)
        except OSError:
            pass
        self._old = self._old_nice = None
