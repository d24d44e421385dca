"""The deploy control loop: the driver at 500 Hz, the policy at the contract's rate (50 Hz).

Per tick: wait for the deadline (hybrid sleep/spin), read the state through the safety layer,
step the phase (damping -> stand-up -> settle -> policy -> damping), poll the policy worker
and submit the next observation on policy ticks, send the safety layer's command, log the row.
Action -> target: q*_t = ema (q_default + scale a_t) + (1 - ema) q*_{t-1}, q* starting at the
measured pose when the policy starts, sent with the contract's Kp and Kd.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s2r import __version__
from s2r.robots import RobotSpec

from .log import DeployLogWriter, policy_columns, tick_columns
from .observation import ACTION_CLIP, ObservationBuilder, trigger_command, velocity_command
from .policy import Policy, PolicyResult, PolicyWorker
from .safety import Fault, SafeDriver, SafetyState
from .timing import Priority, Ticker, reduce_timer_slack
from .types import JointCommand, button_mask

# Seconds after the trigger during which the orientation guard is suspended (the flip turns
# the body past any roll/pitch limit); tasks not listed are never suspended. docs/deploy.md.
AIRBORNE_WINDOW = {"go1-backflip": 1.5, "go1-sideflip": 1.5, "go1-sideroll": 4.0}


@dataclass
class LoopConfig:
    """Phases and rates of a deployment run."""

    duration: float = 10.0  # s of policy control, then damping
    damping_s: float = 0.2  # s in damping after the first state, before the stand-up
    settle_s: float = 0.5  # s standing at the default pose before the policy starts
    exit_damping_s: float = 0.5  # s of damping commands before the program exits
    trigger_after: float | None = 2.0  # s after policy start; None: remote button only
    trigger_button: str = "A"  # '' for none
    guard_window: float | None = None  # None: the task's AIRBORNE_WINDOW
    policy_timeout: float = 0.040  # s an inference may take before the loop goes to damping
    spin_s: float = 5e-5  # spin before each deadline (sleep the rest)
    priority: str = "auto"  # 'auto': SCHED_FIFO (else nice -10) for the loop thread; 'off'
    flush_s: float = 0.5


@dataclass
class RunResult:
    reason: str  # 'duration' | 'estop' | 'fault'
    detail: str
    faults: int
    timing: dict[str, Any]
    t_trip: float | None = None
    t_damping: float | None = None
    trigger_tick: int | None = None
    policy_start_tick: int | None = None
    counters: dict[str, int] = field(default_factory=dict)
    log_dir: str | None = None

    @property
    def exit_code(self) -> int:
        return 3 if self.reason == "fault" else 0

    @property
    def time_to_damping(self) -> float | None:
        if self.t_trip is None or self.t_damping is None:
            return None
        return self.t_damping - self.t_trip


def _pct(x: list[float], p: float) -> float:
    return float(np.percentile(x, p)) if x else 0.0


class ControlLoop:
    """One deployment run of one policy on one SafeDriver."""

    def __init__(
        self, safe: SafeDriver, policy: Policy, robot: RobotSpec, cfg: LoopConfig | None = None,
        log_dir: str | None = None, task: str | None = None, backend: str = "",
    ):  # fmt: skip
        self.safe, self.policy, self.robot = safe, policy, robot
        self.cfg = cfg or LoopConfig()
        c = self.contract = policy.contract
        c.check_robot(robot.name, robot.joint_names)
        self.obs = ObservationBuilder(c)
        self.dt = safe.driver.dt
        self.decimation = int(round(c.control_dt / self.dt))
        if self.decimation < 1 or abs(self.decimation * self.dt - c.control_dt) > 1e-9:
            raise ValueError(f"policy control_dt {c.control_dt} is no multiple of {self.dt}")
        self.task = task or c.task
        self.window = (
            self.cfg.guard_window
            if self.cfg.guard_window is not None
            else AIRBORNE_WINDOW.get(self.task)
        )
        self.log_dir, self.backend = log_dir, backend
        self.q0 = np.asarray(c.default_q, dtype=np.float64)
        self.kp = np.asarray(c.kp, dtype=np.float64)
        self.kd = np.asarray(c.kd, dtype=np.float64)
        self.trigger_mask = (
            button_mask(tuple(self.cfg.trigger_button.split("+"))) if self.cfg.trigger_button else 0
        )

    # ---------------------------------------------------------------- logging
    def _meta(self) -> dict:
        d = self.safe.driver
        return {
            "s2r_version": __version__,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "robot": self.robot.name,
            "task": self.task,
            "joint_names": list(self.robot.joint_names),
            "backend": {"name": d.name, "config": d.config_dict(), "real": d.is_real},
            "policy": {
                "path": getattr(self.policy, "path", None),
                "contract": dataclasses.asdict(self.contract),
            },  # fmt: skip
            "rates": {
                "driver_hz": 1.0 / self.dt,
                "policy_hz": 1.0 / self.contract.control_dt,
                "decimation": self.decimation,
            },  # fmt: skip
            "safety": dataclasses.asdict(self.safe.cfg),
            "loop": dataclasses.asdict(self.cfg),
            "guard_window_s": self.window,
            "safety_states": {s.name: int(s) for s in SafetyState},
            "fault_bits": {f.name: int(f) for f in Fault if f.value},
            "trigger": None,
        }

    def _tick_row(self, t: float, k: int, fresh: bool, cmd: JointCommand) -> list:
        s = self.safe.last
        J, F = self.robot.num_joints, len(self.robot.feet)
        if s is None:
            nan = np.full(3 * J + 4 + 3 + 3 + F, np.nan)
            state = [nan]
        else:
            state = [s.q, s.dq, s.tau_est, s.quat, s.gyro, s.acc, s.foot_force]
        row = [t, k, int(self.safe.sent_state), int(self.safe.sent_faults), int(fresh), *state,
               cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau_ff]  # fmt: skip
        if self.truth:
            ex = s.extra if s is not None else {}
            row += [ex.get("base_pos", np.full(3, np.nan)), ex.get("base_quat", np.full(4, np.nan))]
        return row

    # ---------------------------------------------------------------- run
    def run(self) -> RunResult:
        """Run until the duration ends, an e-stop or a fault; always ends in damping."""
        cfg, safe = self.cfg, self.safe
        old_handlers = self._install_signals()
        old_switch = sys.getswitchinterval()
        writer = None
        prio = Priority(cfg.priority)
        self.priority = prio.raise_()
        worker = PolicyWorker(self.policy, "auto" if prio.got.startswith("SCHED") else "off")
        try:
            safe.connect()
            self.truth = safe.driver.name == "mock"
            if self.log_dir:
                J, F = self.robot.num_joints, len(self.robot.feet)
                writer = DeployLogWriter(
                    self.log_dir, self._meta(), tick_columns(J, F, self.truth),
                    policy_columns(self.contract.obs_dim, self.contract.action_dim), cfg.flush_s,
                )  # fmt: skip
            reduce_timer_slack()
            sys.setswitchinterval(5e-4)
            gc.collect()
            gc.disable()
            return self._loop(worker, writer)
        finally:
            gc.enable()
            prio.restore()
            sys.setswitchinterval(old_switch)
            worker.close()
            self._restore_signals(old_handlers)
            try:
                safe.close()
            finally:
                if writer is not None and not writer._closed.is_set():
                    writer.close(end={"reason": "exception", "detail": "the loop raised"})

    def _loop(self, worker: PolicyWorker, writer: DeployLogWriter | None) -> RunResult:
        cfg, safe, dt, dec = self.cfg, self.safe, self.dt, self.decimation
        ticker = Ticker(dt, cfg.spin_s)
        ema_q = self.q0.copy()
        last_action = np.zeros(self.contract.action_dim)
        t_first = t_standing = t_stop = None
        k0 = trigger_tick = None
        pending: tuple[np.ndarray, np.ndarray, int, float] | None = None
        prev_buttons = 0
        steps = overruns = 0
        latencies: list[float] = []
        work: list[float] = []
        ticker.start()
        t0 = ticker.t0
        if writer is not None:  # the wall clock of t = 0 (log staleness checks)
            writer.update_meta(t0_unix=time.time() - (time.perf_counter() - t0))
        k = -1
        while True:
            now = ticker.wait()
            k += 1
            s = safe.read(now)
            fresh = s is not None
            if fresh and t_first is None:
                t_first = now
            st = safe.state
            desired = None
            if st == SafetyState.DAMPING and t_first is not None and now - t_first >= cfg.damping_s:
                safe.request_standup()
            elif st == SafetyState.STANDING:
                t_standing = now if t_standing is None else t_standing
                if now - t_standing >= cfg.settle_s and safe.request_policy():
                    k0 = k
                    ema_q = safe.last.q.copy()
                    last_action[:] = 0.0
                    self.obs.reset()
                    self.policy.reset()
            if safe.state == SafetyState.POLICY:
                r = worker.poll()
                if r is not None:
                    ema_q, last_action = self._apply_result(
                        r, pending, ema_q, last_action, writer, t0, latencies
                    )
                    pending = None
                kp = k - k0
                s_last = safe.last
                pressed = s_last.buttons & ~prev_buttons if s_last is not None else 0
                if trigger_tick is None and (
                    (cfg.trigger_after is not None and kp * dt >= cfg.trigger_after - 1e-9)
                    or (self.trigger_mask and (pressed & self.trigger_mask) == self.trigger_mask)
                ):
                    trigger_tick = k
                    if self.window:
                        safe.suspend_orientation(now + self.window)
                    if writer is not None:
                        writer.update_meta(trigger={"tick": k, "t": now - t0,
                                                    "policy_t": kp * dt})  # fmt: skip
                if kp % dec == 0 and safe.state == SafetyState.POLICY:
                    if worker.busy:
                        overruns += 1
                    else:
                        cmd_in = self._command(k, trigger_tick, s_last)
                        frame = self.obs.frame(s_last.quat, s_last.q, s_last.dq, last_action,
                                               cmd_in)  # fmt: skip
                        obs = self.obs.push(frame)
                        worker.submit(obs, k)
                        pending = (obs, cmd_in, k, now)
                        steps += 1
                if worker.busy and now - worker.submitted_at > cfg.policy_timeout:
                    safe.trip(
                        Fault.POLICY_LATE,
                        f"no action for {1e3 * (now - worker.submitted_at):.0f} ms",
                    )
                if kp * dt >= cfg.duration - 1e-9:
                    safe.finish()
                desired = JointCommand.position(ema_q, self.kp, self.kd)
            if safe.last is not None:
                prev_buttons = safe.last.buttons
            if safe.stopped and t_stop is None:
                t_stop = now
            cmd = safe.send(desired)
            if writer is not None:
                writer.tick_row(self._tick_row(now - t0, k, fresh, cmd))
                writer.maybe_flush(now)
            work.append(time.perf_counter() - now)
            if t_stop is not None and now - t_stop >= cfg.exit_damping_s:
                break
        timing = ticker.stats()
        timing.update(
            policy_steps=steps,
            policy_overruns=overruns,
            policy_latency_p50_us=_pct(latencies, 50) * 1e6,
            policy_latency_p99_us=_pct(latencies, 99) * 1e6,
            tick_work_p50_us=_pct(work, 50) * 1e6,
            tick_work_p99_us=_pct(work, 99) * 1e6,
            priority=self.priority,
        )
        if safe.state == SafetyState.DONE:
            reason = "duration"
        elif safe.state == SafetyState.ESTOP:
            reason = "estop"
        else:
            reason = "fault"
        res = RunResult(
            reason=reason, detail=safe.reason, faults=int(safe.faults), timing=timing,
            t_trip=safe.t_trip, t_damping=safe.t_damping, trigger_tick=trigger_tick,
            policy_start_tick=k0, counters=safe.driver.counters(), log_dir=self.log_dir,
        )  # fmt: skip
        if writer is not None:
            writer.close(end={"reason": reason, "detail": safe.reason, "faults": int(safe.faults),
                              "time_to_damping_s": res.time_to_damping}, timing=timing,
                         counters=res.counters,
                         events=[(e[0] - t0, e[1], e[2]) for e in safe.events])  # fmt: skip
        return res

    def _command(self, k: int, trigger_tick: int | None, s) -> np.ndarray:
        if self.contract.command == "velocity":
            return velocity_command(s.sticks)
        t = None if trigger_tick is None else (k - trigger_tick) * self.dt
        return trigger_command(t)

    def _apply_result(
        self, r: PolicyResult, pending, ema_q, last_action, writer, t0, latencies
    ) -> tuple[np.ndarray, np.ndarray]:
        latencies.append(r.latency)
        a = r.action
        if a is None or not np.isfinite(a).all():
            self.safe.trip(Fault.NONFINITE_COMMAND, r.error or "the policy returned NaN or inf")
        else:
            a = np.clip(a, -ACTION_CLIP, ACTION_CLIP)
            e = self.contract.ema
            ema_q = e * (self.q0 + self.contract.action_scale * a) + (1 - e) * ema_q
            last_action = a
        if writer is not None and pending is not None:
            obs, cmd_in, k, t_obs = pending
            act = a if a is not None else np.full(self.contract.action_dim, np.nan)
            writer.policy_row([t_obs - t0, k, obs, act, cmd_in, r.latency * 1e6])
        return ema_q, last_action

    # ---------------------------------------------------------------- signals
    def _install_signals(self) -> dict:
        if threading.current_thread() is not threading.main_thread():
            return {}
        old = {}

        def handler(signum, frame):  # noqa: ARG001
            self.safe.trip(Fault.ESTOP_SIGNAL, signal.Signals(signum).name)

        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, handler)
        return old

    def _restore_signals(self, old: dict) -> None:
        for sig, h in old.items():
            signal.signal(sig, h)


def summary(res: RunResult) -> str:
    """The human-readable end-of-run report (loop timing first)."""
    t = res.timing
    lines = [
        f"end: {res.reason}" + (f" ({res.detail})" if res.detail else ""),
        f"driver loop {t['ticks']} ticks: jitter p50 {t['jitter_p50_us']:.1f} us, p99 "
        f"{t['jitter_p99_us']:.1f} us, max {t['jitter_max_us']:.1f} us; missed ticks "
        f"{t['missed_ticks']}; work per tick p99 {t['tick_work_p99_us']:.0f} us; "
        f"{t['priority']}",
        f"policy {t['policy_steps']} steps: overruns {t['policy_overruns']}; latency p50 "
        f"{t['policy_latency_p50_us']:.0f} us, p99 {t['policy_latency_p99_us']:.0f} us",
    ]
    if res.time_to_damping is not None:
        lines.append(f"trip to damping: {1e3 * res.time_to_damping:.2f} ms")
    if res.counters:
        lines.append("link: " + json.dumps(res.counters))
    if res.log_dir:
        lines.append(f"log: {res.log_dir}")
    return "\n".join(lines)
