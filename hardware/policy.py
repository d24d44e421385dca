"""Running the policy beside the 500 Hz loop: a worker thread with one request slot.

The loop submits an observation every control period and polls for the action on later
ticks; onnxruntime releases the GIL while it runs, so the loop keeps ticking (and its
watchdog keeps watching) even when an inference is late or hangs. Any exception of the
policy comes back as the result's `error`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from s2r.contract import PolicyContract

from .timing import Priority


class Policy(Protocol):
    contract: PolicyContract

    def reset(self) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


def load_policy(path: str, robot_name: str) -> Policy:
    """The exported ONNX policy, checked against the robot (ContractError on a mismatch)."""
    from .onnx_policy import OnnxPolicy

    return OnnxPolicy(path, robot_name)


@dataclass
class PolicyResult:
    action: np.ndarray | None
    error: str
    submitted: float  # perf_counter of submit
    done: float  # perf_counter when the action was ready
    tag: int  # what the caller passed to submit (the tick)

    @property
    def latency(self) -> float:
        return self.done - self.submitted


class PolicyWorker:
    """One background thread running `policy.act` on request."""

    def __init__(self, policy: Policy, priority: str = "off", rt_priority: int = 49):
        self.policy = policy
        self.priority = Priority(priority, rt_priority)
        self._cv = threading.Condition()
        self._obs: np.ndarray | None = None
        self._tag = 0
        self._submitted = 0.0
        self._result: PolicyResult | None = None
        self._busy = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="policy")
        self._thread.start()

    @property
    def busy(self) -> bool:
        """True from submit until the result has been polled."""
        return self._busy

    @property
    def submitted_at(self) -> float:
        return self._submitted

    def submit(self, obs: np.ndarray, tag: int) -> bool:
        """Queue one inference; False (nothing queued) while the previous one is pending."""
        with self._cv:
            if self._busy:
                return False
            self._obs, self._tag, self._busy = obs, tag, True
            self._submitted = time.perf_counter()
            self._cv.notify()
        return True

    def poll(self) -> PolicyResult | None:
        """The finished result, once; None while running or idle."""
        r = self._result
        if r is None:
            return None
        with self._cv:
            self._result, self._busy = None, False
        return r

    def _run(self) -> None:
        self.priority.raise_()  # this thread only
        while True:
            with self._cv:
                while self._obs is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                obs, tag, t0 = self._obs, self._tag, self._submitted
                self._obs = None
            try:
                a = np.asarray(self.policy.act(obs), dtype=np.float64)
                err = ""
            except Exception as e:  # a policy error must reach the loop, not kill the thread
                a, err = None, f"{type(e).__name__}: {e}"
            self._result = PolicyResult(a, err, t0, time.perf_counter(), tag)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=1.0)
