"""`s2r compare`: a deployment log against a simulation of the same run (the paper's Fig. 4).

The simulation is the training robot model (`s2r.robots.build_model`, nominal physics unless
`--randomization` says otherwise) stepped at the log's tick period. It starts from the
logged state of the first readable tick (joint q and dq, the IMU orientation, the base
position if logged, else the robot is put on the floor: its lowest point touching, lowered
into the soft contact until its weight is carried) and
is driven either by the logged motor commands, tick by tick (`open-loop`), or by the same
ONNX policy on simulated readings, with the log's policy start, trigger tick and inference
delays (`closed-loop`); ticks outside the log's policy phase replay the logged commands in
both modes. Log and simulation share the tick axis, so the trigger aligns them; a cross-
correlation of the turn angle within +-0.2 s is reported (and applied with `--align xcorr`).

Metrics over the log's policy phase: per-joint RMSE of q and dq, RMSE of roll, pitch and yaw
(unwrapped; z-x-y angles for tasks that turn about y so a back-flip's pitch is continuous,
z-y-x otherwise), the stages of both traces from the task's own transition rules and the
success of both (the task's success rule: full turn, upright, feet down). Imports numpy,
mujoco, onnxruntime (closed loop) and matplotlib (figures); never torch.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections import deque
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import click
import mujoco
import numpy as np

from hardware.log import FORMAT, VERSION, DeployLog, DeployLogError, read_log
from hardware.observation import trigger_command
from hardware.types import pos_off, vel_off
from s2r.robots import (
    ContactConfig,
    RobotSpec,
    build_model,
    get_robot,
    joint_addresses,
    sensor_layout,
)
from s2r.tasks import get_task
from s2r.tasks.base import SimState, Task

MODES = ("open-loop", "closed-loop")
XCORR_WINDOW_S = 0.2
FOOT_CONTACT_N = 10.0  # as the training env (s2r.env.FOOT_CONTACT_N)
POLICY_STATE = 3  # SafetyState.POLICY, when the log's meta does not name it
DEFAULT_RATE_HZ = 500.0


class CompareError(ValueError):
    """A log or option with which no comparison can be made (the message says why)."""


# ---------------------------------------------------------------------------- physics
@dataclass
class Physics:
    """Physics of the comparison simulation; the defaults are the training model's nominal."""

    contact: str = "elliptic"  # ContactConfig preset
    friction: float | None = None  # sliding friction of every geom; None: the model's own
    motor_strength: float = 1.0  # scales every motor torque
    kp_factor: float = 1.0
    kd_factor: float = 1.0
    added_mass: float = 0.0  # kg on the base
    motor_offset: float = 0.0  # rad added to every joint encoder reading
    # commands reach the motors this many ticks late (500 Hz); 15 = the 30 ms delay of the
    # training model, also the mock robot's default
    cmd_latency_ticks: int = 15


_PHYSICS_KEYS = {f.name for f in fields(Physics)}


def resolve_physics(name: str, meta: dict) -> tuple[Physics, list[str]]:
    """`--randomization`: 'nominal', 'log' (a mock log's backend physics), KEY=VALUE
    overrides (e.g. 'motor_strength=0.85,friction=0.3'), or a comma list of these."""
    phys, notes = Physics(), []
    for item in (p.strip() for p in (name or "nominal").split(",")):
        if not item or item == "nominal":
            continue
        if item == "log":
            be = meta.get("backend") or {}
            cfg = be.get("config") or {}
            if be.get("name") != "mock":
                notes.append(f"randomization 'log': a {be.get('name')!r} log has no simulated "
                             "physics; nominal used")  # fmt: skip
                continue
            kw = {k: cfg[k] for k in _PHYSICS_KEYS & set(cfg)}
            phys = replace(phys, **kw)
            continue
        if "=" not in item:
            raise CompareError(
                f"randomization {item!r}: use 'nominal', 'log' or KEY=VALUE with KEY in "
                f"{', '.join(sorted(_PHYSICS_KEYS))}"
            )
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in _PHYSICS_KEYS:
            raise CompareError(f"randomization key {k!r} unknown; known: {sorted(_PHYSICS_KEYS)}")
        try:
            val: Any = v if k == "contact" else int(v) if k == "cmd_latency_ticks" else float(v)
        except ValueError:
            raise CompareError(f"randomization {k}={v!r} is not a number") from None
        phys = replace(phys, **{k: val})
    return phys, notes


# ---------------------------------------------------------------------------- simulation
def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


def _quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=np.float64)


@dataclass
class Reading:
    """One simulated reading, as a log row holds it."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    quat: np.ndarray
    gyro: np.ndarray
    foot_force: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray


class ReplaySim:
    """The training robot model at the log's tick period, driven by motor commands.

    Motor law as on the robot: tau = clip(s (tau_ff + Kp (q* - q) + Kd (dq* - dq)), limit),
    PosStopF/VelStopF sentinels switch the terms off. Readings are of one instant (sensors are
    recomputed after each step).
    """

    def __init__(self, robot: RobotSpec, physics: Physics, dt: float):
        self.robot, self.phys, self.dt = robot, physics, dt
        contact = replace(ContactConfig.named(physics.contact), timestep=dt)
        self.model = m = build_model(robot, contact)
        self.data = mujoco.MjData(m)
        self.qadr, self.vadr = joint_addresses(m, robot)
        self.feet = np.asarray(sensor_layout(m, robot).groups["feet"])
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.imu_site)
        if self.site < 0:
            raise CompareError(f"{robot.name} model has no IMU site {robot.imu_site!r}")
        self.site_quat = m.site_quat[self.site].copy()  # IMU in the base frame
        self.site_rot = np.zeros(9)
        mujoco.mju_quat2Mat(self.site_rot, self.site_quat)
        self.site_rot = self.site_rot.reshape(3, 3)
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.base_body)
        if physics.friction is not None:
            m.geom_friction[:, 0] = physics.friction
        m.body_mass[base] += physics.added_mass
        mujoco.mj_setConst(m, self.data)
        self.floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.colliders = [
            g for g in range(m.ngeom)
            if g != self.floor and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]  # fmt: skip
        self.foot_geoms = np.array([
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f[5:]) for f in robot.feet
            if f.startswith("geom:")
        ], dtype=np.int64)  # fmt: skip
        self.J = robot.num_joints
        self.offset = np.full(self.J, physics.motor_offset)
        self._cmds: deque = deque()
        self._kin = mujoco.MjData(m)

    # ------------------------------------------------------------------ state
    def base_quat_of(self, imu_quat: np.ndarray) -> np.ndarray:
        """The base orientation whose IMU site reads `imu_quat`."""
        q = _quat_mul(imu_quat, _quat_conj(self.site_quat))
        return q / np.linalg.norm(q)

    def lowest_point(self, q: np.ndarray, imu_quat: np.ndarray) -> float:
        """World z of the lowest collision point with the base at the origin."""
        d = self._kin
        d.qpos[:] = self.model.qpos0
        d.qpos[0:3] = 0.0
        d.qpos[3:7] = self.base_quat_of(imu_quat)
        d.qpos[self.qadr] = q - self.offset
        mujoco.mj_kinematics(self.model, d)
        ft = np.zeros(6)
        dist = [
            mujoco.mj_geomDistance(self.model, d, g, self.floor, 10.0, ft)
            for g in self.colliders
        ]  # fmt: skip
        return float(min(dist))

    def foot_height(self, q: np.ndarray, imu_quat: np.ndarray) -> np.ndarray:
        """(N,) base height above the lowest foot from joint angles and orientation alone
        (the state estimate of a robot without base position: exact while a foot is down)."""
        d, m = self._kin, self.model
        out = np.full(len(q), np.nan)
        d.qpos[:] = m.qpos0
        d.qpos[0:3] = 0.0
        r = m.geom_size[self.foot_geoms, 0]
        for i in range(len(q)):
            if not (np.isfinite(q[i]).all() and np.isfinite(imu_quat[i]).all()):
                continue
            d.qpos[3:7] = self.base_quat_of(imu_quat[i])
            d.qpos[self.qadr] = q[i]
            mujoco.mj_kinematics(m, d)
            out[i] = -np.min(d.geom_xpos[self.foot_geoms, 2] - r)
        return out

    def reset(
        self, q: np.ndarray, dq: np.ndarray, imu_quat: np.ndarray, gyro: np.ndarray,
        base_pos: np.ndarray | None = None, base_vel: np.ndarray | None = None,
        cmd: tuple | None = None,
    ) -> float:  # fmt: skip
        """Set the state from one log row (its command `cmd` holds the legs while an unknown
        base height is found); returns the base height used."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        known = base_pos is not None and np.isfinite(base_pos).all()
        pos = np.asarray(base_pos, dtype=np.float64) if known else np.zeros(3)
        d.qpos[0:3] = pos
        d.qpos[3:7] = self.base_quat_of(imu_quat)
        d.qpos[self.qadr] = q - self.offset
        if base_vel is not None and np.isfinite(base_vel).all():
            d.qvel[0:3] = base_vel
        d.qvel[3:6] = self.site_rot @ np.asarray(gyro, dtype=np.float64)
        d.qvel[self.vadr] = dq
        self._cmds.clear()
        if not known:
            d.qpos[2] = self._rest_height(-self.lowest_point(q, imu_quat), cmd)
        mujoco.mj_forward(m, d)
        return float(d.qpos[2])

    def _rest_height(self, z_touch: float, cmd: tuple | None, sink: float = 0.05) -> float:
        """Base height between the lowest point touching the floor and `sink` lower where
        the base's vertical acceleration vanishes (soft feet sink under the weight; the
        Go1's by about 1 cm); z_touch when no such height (the robot is in the air)."""
        m, d = self.model, self.data
        if cmd is not None:
            self._apply(*cmd)

        def acc(z: float) -> float:
            d.qpos[2] = z
            mujoco.mj_forward(m, d)
            return float(d.qacc[2])

        lo, hi = z_touch - sink, z_touch
        if acc(hi) >= 0 or acc(lo) <= 0:
            return z_touch
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if acc(mid) > 0 else (lo, mid)
        return 0.5 * (lo + hi)

    def command(
        self, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau_ff: np.ndarray
    ) -> None:
        """The motor command of the next steps (after the physics' command latency; the
        first command after a reset stands in for the ticks before it, as in the mock)."""
        if not self._cmds:
            self._cmds.extend([(q, dq, kp, kd, tau_ff)] * self.phys.cmd_latency_ticks)
        self._cmds.append((q, dq, kp, kd, tau_ff))
        if len(self._cmds) > self.phys.cmd_latency_ticks:
            self._apply(*self._cmds.popleft())

    def _apply(
        self, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau_ff: np.ndarray
    ) -> None:
        m, p = self.model, self.phys
        off_q, off_dq = pos_off(q), vel_off(dq)
        kp = np.where(off_q, 0.0, kp) * p.kp_factor
        kd = np.where(off_dq, 0.0, kd) * p.kd_factor
        qd = np.where(off_q, 0.0, q) - self.offset
        dqd = np.where(off_dq, 0.0, dq)
        s = p.motor_strength
        m.actuator_gainprm[:, 0] = s
        m.actuator_biasprm[:, 1] = -s * kp
        m.actuator_biasprm[:, 2] = -s * kd
        self.data.ctrl[:] = tau_ff + kp * qd + kd * dqd

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, n)
        mujoco.mj_forward(self.model, self.data)

    def read(self) -> Reading:
        d = self.data
        bq = d.qpos[3:7].copy()
        quat = _quat_mul(bq, self.site_quat)
        f = d.sensordata[self.feet[:, None] + np.arange(3)]
        return Reading(
            q=d.qpos[self.qadr] + self.offset,
            dq=d.qvel[self.vadr].copy(),
            tau=d.actuator_force.copy(),
            quat=quat,
            gyro=self.site_rot.T @ d.qvel[3:6],
            foot_force=np.linalg.norm(f, axis=1),
            base_pos=d.qpos[0:3].copy(),
            base_quat=bq,
        )


# ---------------------------------------------------------------------------- log loading
def load_log(directory: str | Path, robot: str = "go1") -> DeployLog:
    """`read_log`, and for a log whose meta.json is missing or corrupt but whose ticks.csv is
    readable: the ticks with an assumed meta (robot `robot`, 500 Hz, no trigger), warned."""
    d = Path(directory)
    try:
        return read_log(d)
    except DeployLogError as e:
        version = (d / "meta.json").is_file() and "log version" in str(e)
        if version or not (d / "ticks.csv").is_file():  # another format, or no ticks at all
            raise
        reason = str(e)
    tmp = Path(tempfile.mkdtemp(prefix="s2r-compare-"))
    try:
        meta = {"format": FORMAT, "version": VERSION, "robot": robot, "complete": True,
                "rates": {"driver_hz": DEFAULT_RATE_HZ}, "trigger": None}  # fmt: skip
        (tmp / "meta.json").write_text(json.dumps(meta))
        for name in ("ticks.csv", "policy.csv"):
            if (d / name).is_file():
                os.symlink((d / name).resolve(), tmp / name)
        log = read_log(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    log.meta["complete"] = False
    log.truncated = True
    log.warnings.insert(0, f"{reason}: compared with an assumed meta (robot {robot}, "
                           f"{DEFAULT_RATE_HZ:g} Hz, no trigger, no policy)")  # fmt: skip
    return log


# ---------------------------------------------------------------------------- traces
@dataclass
class Trace:
    """Per-row arrays of one trace (the log or the simulation), NaN where unknown."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    quat: np.ndarray
    gyro: np.ndarray
    foot_force: np.ndarray
    base_pos: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int, J: int, F: int) -> Trace:
        def nan(*s: int) -> np.ndarray:
            return np.full((n, *s), np.nan)

        return cls(nan(J), nan(J), nan(J), nan(4), nan(3), nan(F), nan(3))

    def put(self, i: int, r: Reading) -> None:
        self.q[i], self.dq[i], self.tau[i], self.quat[i] = r.q, r.dq, r.tau, r.quat
        self.gyro[i], self.foot_force[i], self.base_pos[i] = r.gyro, r.foot_force, r.base_pos


def log_trace(log: DeployLog) -> Trace:
    T = log.ticks
    return Trace(T["q"], T["dq"], T["tau_est"], T["quat"], T["gyro"], T["foot_force"],
                 T.get("base_pos"))  # fmt: skip


@dataclass
class RunInfo:
    """What the comparison needs of a log besides its traces."""

    dt: float
    t: np.ndarray  # (N,) trace time, s from the first row
    ticks: np.ndarray
    first: int  # first row with a finite state
    policy_rows: np.ndarray  # bool (N,)
    k0: int | None  # row of the policy start
    trigger_row: int | None
    steps: np.ndarray  # (N,) physics steps after each row
    lockstep: bool


def run_info(log: DeployLog) -> RunInfo:
    T, meta = log.ticks, log.meta
    n = log.num_ticks
    if n < 2:
        raise CompareError(f"the log holds {n} readable tick row(s): nothing to compare")
    hz = float((meta.get("rates") or {}).get("driver_hz") or DEFAULT_RATE_HZ)
    dt = 1.0 / hz
    ok = np.isfinite(T["q"]).all(axis=1) & np.isfinite(T["quat"]).all(axis=1)
    ok &= np.isfinite(T["dq"]).all(axis=1)
    if not ok.any():
        raise CompareError("no tick row of the log holds a robot state")
    first = int(np.flatnonzero(ok)[0])
    ticks = T["tick"].astype(np.int64)
    lockstep = not bool((meta.get("backend") or {}).get("real", False))
    if lockstep:  # the physics steps once per command
        t = (ticks - ticks[0]) * dt
        steps = np.ones(n, dtype=np.int64)
    else:  # a real robot: the command holds for the wall time until the next one
        t = T["t"] - T["t"][0]
        steps = np.maximum(1, np.rint(np.diff(t, append=t[-1] + dt) / dt)).astype(np.int64)
    pstate = int((meta.get("safety_states") or {}).get("POLICY", POLICY_STATE))
    pol = T["safety_state"] == pstate
    pol[:first] = False
    k0 = int(np.flatnonzero(pol)[0]) if pol.any() else None
    if k0 is not None:  # the one policy phase of a run
        ends = np.flatnonzero(~pol[k0:])
        if len(ends):
            pol[k0 + ends[0] :] = False
    trig = meta.get("trigger") or {}
    rows = np.flatnonzero(ticks == trig.get("tick", -1)) if trig else []
    return RunInfo(dt, t, ticks, first, pol, k0, int(rows[0]) if len(rows) else None, steps,
                   lockstep)  # fmt: skip


def _initial_base_vel(log: DeployLog, i: int, dt: float) -> np.ndarray | None:
    """World base velocity at row i from logged positions (semi-implicit Euler consistent)."""
    p = log.ticks.get("base_pos")
    if p is None or i + 2 >= len(p) or not np.isfinite(p[i : i + 3]).all():
        return None
    return (3 * p[i + 1] - 2 * p[i] - p[i + 2]) / dt


# ---------------------------------------------------------------------------- closed loop
class _PolicyDriver:
    """The deploy loop's policy phase on simulated readings (same start, trigger, delays)."""

    def __init__(self, path: str, log: DeployLog, info: RunInfo, robot: RobotSpec):
        from hardware.observation import ACTION_CLIP, ObservationBuilder
        from hardware.onnx_policy import OnnxPolicy

        self.policy = OnnxPolicy(path, robot.name)
        c = self.c = self.policy.contract
        self.obs = ObservationBuilder(c)
        self.clip = ACTION_CLIP
        self.dec = max(1, int(round(c.control_dt / info.dt)))
        self.q0 = np.asarray(c.default_q, dtype=np.float64)
        self.kp = np.asarray(c.kp, dtype=np.float64)
        self.kd = np.asarray(c.kd, dtype=np.float64)
        safety = log.meta.get("safety") or {}
        self.kp_max, self.kd_max = safety.get("kp_max", 100.0), safety.get("kd_max", 10.0)
        a = robot.arrays()
        self.q_lo, self.q_hi, self.tau_lim = a["hard_q_min"], a["hard_q_max"], a["torque_limit"]
        self.info, self.log = info, log
        self.delays = self._delays()
        self.P = log.policy

    def _delays(self) -> dict[int, int]:
        """tick of each logged inference -> ticks until its action was applied: where q*
        first changes after it, else from its latency, else 1."""
        P, T, info = self.log.policy, self.log.ticks, self.info
        if "tick" not in P:
            return {}
        row_of = {int(k): i for i, k in enumerate(info.ticks)}
        out = {}
        qd = T["q_des"]
        for n, k in enumerate(P["tick"].astype(np.int64)):
            i = row_of.get(int(k))
            if i is None:
                continue
            hi = min(i + self.dec, len(qd) - 1)
            ch = np.flatnonzero(np.abs(qd[i + 1 : hi + 1] - qd[i:hi]).max(axis=1) > 1e-9)
            if len(ch):
                out[int(k)] = int(ch[0]) + 1
                continue
            lat = P.get("latency_us")
            if lat is not None and np.isfinite(lat[n]):
                later = np.flatnonzero(T["t"][i + 1 : hi + 1] - T["t"][i] >= lat[n] * 1e-6)
                out[int(k)] = int(later[0]) + 1 if len(later) else self.dec
        return out

    def start(self, r: Reading) -> None:
        self.ema = r.q.copy()
        self.last_action = np.zeros(self.c.action_dim)
        self.obs.reset()
        self.policy.reset()
        self.pending: tuple[int, np.ndarray] | None = None
        self.overruns = 0

    def _command_in(self, i: int) -> np.ndarray:
        if self.c.command != "velocity":
            tr = self.info.trigger_row
            dt = None if tr is None or i < tr else (self.info.ticks[i] - self.info.ticks[tr])
            return trigger_command(None if dt is None else dt * self.info.dt)
        P = self.P  # a velocity command comes from the sticks: the logged one
        if "tick" not in P or not len(P["tick"]):
            return np.zeros(3)
        j = np.searchsorted(P["tick"], self.info.ticks[i], side="right") - 1
        return P["command"][j] if j >= 0 else np.zeros(3)

    def tick(self, i: int, r: Reading) -> tuple[np.ndarray, ...]:
        """The command of row i (a policy row) from reading r."""
        k = int(self.info.ticks[i])
        if self.pending is not None and self.pending[0] <= k:
            a = np.clip(self.pending[1], -self.clip, self.clip)
            e = self.c.ema
            self.ema = e * (self.q0 + self.c.action_scale * a) + (1 - e) * self.ema
            self.last_action, self.pending = a, None
        if (k - int(self.info.ticks[self.info.k0])) % self.dec == 0:
            if self.pending is not None:
                self.overruns += 1
            else:
                f = self.obs.frame(r.quat, r.q, r.dq, self.last_action, self._command_in(i))
                a = np.asarray(self.policy.act(self.obs.push(f)), dtype=np.float64)
                if not np.isfinite(a).all():
                    raise CompareError(f"the policy returned NaN or inf at tick {k}")
                self.pending = (k + self.delays.get(k, 1), a)
        kp = np.clip(self.kp, 0.0, self.kp_max)
        kd = np.clip(self.kd, 0.0, self.kd_max)
        q = np.clip(self.ema, self.q_lo, self.q_hi)  # as the safety layer clamps
        span = self.tau_lim / np.maximum(kp, 1e-9)
        q = np.clip(q, r.q - span, r.q + span)
        z = np.zeros_like(q)
        return q, z, kp, kd, z


def _policy_path(meta: dict, fallback: str | None, log_dir: Path) -> tuple[str, list[str]]:
    notes = []
    logged = (meta.get("policy") or {}).get("path")
    for cand in (logged, log_dir / str(logged) if logged else None):
        if cand and Path(cand).is_file():
            return str(cand), notes
    if logged:
        notes.append(f"the logged policy {logged} is not here; --policy {fallback} used")
    if fallback and Path(fallback).is_file():
        return str(fallback), notes
    raise CompareError(
        f"closed-loop needs the run's policy: the log names {logged!r} and --policy "
        f"{fallback!r}, neither is a file"
    )


def simulate(
    log: DeployLog, info: RunInfo, robot: RobotSpec, physics: Physics, mode: str,
    policy_path: str | None = None,
) -> tuple[Trace, dict]:  # fmt: skip
    """The simulated trace of the run, row by row beside the log's."""
    if mode not in MODES:
        raise CompareError(f"mode {mode!r}; use one of {MODES}")
    T = log.ticks
    n, J, F = log.num_ticks, robot.num_joints, T["foot_force"].shape[1]
    sim = ReplaySim(robot, physics, info.dt)
    i0 = info.first
    bp = T.get("base_pos")
    cmd = [T[k] for k in ("q_des", "dq_des", "kp", "kd", "tau_ff")]
    c0 = tuple(x[i0] for x in cmd)
    h0 = sim.reset(T["q"][i0], T["dq"][i0], T["quat"][i0], T["gyro"][i0],
                   None if bp is None else bp[i0], _initial_base_vel(log, i0, info.dt),
                   c0 if all(np.isfinite(x).all() for x in c0) else None)  # fmt: skip
    out = Trace.empty(n, J, F)
    drv = None
    if mode == "closed-loop" and info.k0 is not None:
        drv = _PolicyDriver(policy_path or "", log, info, robot)
    for i in range(i0, n):
        r = sim.read()
        out.put(i, r)
        if i == n - 1:
            break
        if drv is not None and info.policy_rows[i]:
            if i == info.k0:
                drv.start(r)
            sim.command(*drv.tick(i, r))
        else:
            c = [x[i] for x in cmd]
            if not all(np.isfinite(x).all() for x in c):
                c = [np.full(J, 2.146e9), np.zeros(J), np.zeros(J), np.zeros(J), np.zeros(J)]
            sim.command(*c)
        sim.step(int(info.steps[i]))
    extra = {
        "start_height": h0,
        "start_row": i0,
        "base_height_from": "base_pos" if bp is not None else "at rest on the floor",
    }
    if drv is not None:
        extra["policy_overruns"] = drv.overruns
        extra["policy_contract"] = drv.c
    extra["sim"] = sim
    return out, extra


# ---------------------------------------------------------------------------- orientation
def rotations(quat: np.ndarray) -> np.ndarray:
    """(N,4) wxyz -> (N,3,3) body to world (NaN rows stay NaN)."""
    q = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)  # fmt: skip


def euler(quat: np.ndarray, turn_axis: int = 1) -> np.ndarray:
    """(N,3) roll, pitch, yaw, unwrapped over time. turn_axis 1 (a back-flip): intrinsic
    z-x-y (yaw, roll, pitch) so pitch is continuous through a full turn; else z-y-x."""
    return euler_from_rot(rotations(quat), turn_axis)


def euler_from_rot(R: np.ndarray, turn_axis: int = 1) -> np.ndarray:
    """`euler` of (N,3,3) body-to-world rotation matrices."""
    if turn_axis == 1:
        roll = np.arcsin(np.clip(R[:, 2, 1], -1, 1))
        pitch = np.arctan2(-R[:, 2, 0], R[:, 2, 2])
        yaw = np.arctan2(-R[:, 0, 1], R[:, 1, 1])
    else:
        roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        pitch = np.arcsin(np.clip(-R[:, 2, 0], -1, 1))
        yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    out = np.stack([roll, pitch, yaw], axis=1)
    ok = np.isfinite(out).all(axis=1)
    out[ok] = np.unwrap(out[ok], axis=0)
    return out


# ---------------------------------------------------------------------------- stages
@dataclass
class Stages:
    """Stages of one trace from the task's transition rules, sampled at the policy rate."""

    rows: np.ndarray  # rows sampled
    stage: np.ndarray  # stage index at each sampled row
    entries: dict[str, float | None]  # stage -> entry time (trace time), None: not reached
    success: bool
    failed_at: float | None
    turn: float
    upright: float  # z_B . z_W at the end
    height_from: str


def derive_stages(
    task: Task, robot: RobotSpec, info: RunInfo, tr: Trace, height: np.ndarray,
    height_from: str, threshold: float, stride: int,
) -> Stages:  # fmt: skip
    """Run the task's stage machine over a trace (the env's order: turn, half turn, fail,
    transitions). Time starts at the policy start; the stand->sit rule's start time is the
    trigger. Link contacts are unknown on a robot, so they are false for both traces."""
    names = task.stages
    if info.k0 is None:
        return Stages(np.zeros(0, int), np.zeros(0, int), dict.fromkeys(names), False, None,
                      0.0, float("nan"), height_from)  # fmt: skip
    rows = np.flatnonzero(info.policy_rows)[::stride]
    rows = rows[np.isfinite(tr.q[rows]).all(axis=1)]
    t0 = info.t[info.k0]
    t_trig = info.t[info.trigger_row] - t0 if info.trigger_row is not None else math.inf
    R = rotations(tr.quat[rows])
    r = robot.arrays()
    links = {g: np.zeros((1, len(v)), dtype=bool) for g, v in robot.body_links.items()}
    stage, st_time, turn, half = 0, 0.0, 0.0, False
    entries: dict[str, float | None] = dict.fromkeys(names)
    entries[names[0]] = float(info.t[rows[0]]) if len(rows) else None
    failed_at, seq = None, np.zeros(len(rows), dtype=np.int64)
    turn_idx = [names.index(s) for s in task.turn_stages]
    s = None
    prev_t = info.t[rows[0]] if len(rows) else 0.0
    for j, i in enumerate(rows):
        dt = info.t[i] - prev_t
        prev_t = info.t[i]
        ff = tr.foot_force[i][None]
        t_rel = info.t[i] - t0
        cmd = trigger_command(t_rel - t_trig if t_rel >= t_trig else None)[None]
        s = SimState(
            height=np.array([height[i]]), rot=R[j : j + 1], lin_vel=np.zeros((1, 3)),
            ang_vel=tr.gyro[i][None], q=tr.q[i][None], qd=tr.dq[i][None], tau=tr.tau[i][None],
            foot_contact=ff > threshold, foot_force=ff,
            link_contact={g: np.zeros(1, dtype=bool) for g in robot.body_links},
            link_each=links, t=np.array([t_rel]), stage=np.array([stage]),
            stage_time=np.array([st_time]), start_time=np.array([t_trig]),
            turn=np.array([turn]), command=cmd, robot=robot,
            q_default=r["default_q"], q_min=r["q_min"], q_max=r["q_max"],
            half_turned=np.array([half]), foot_touch=ff > 1.0,
        )  # fmt: skip
        if stage in turn_idx:
            turn += task.turn_sign * tr.gyro[i, task.turn_axis] * dt
            s.turn = np.array([turn])
            if task.half_turn_when is not None:
                half = half or bool(task.half_turn_when(s)[0] > 0)
                s.half_turned = np.array([half])
        if failed_at is None and task.fail(s)[0] > 0:
            failed_at = float(info.t[i])
        new, moved = task.advance(np.array([stage]), s)
        seq[j] = stage
        if moved[0]:
            stage, st_time = int(new[0]), 0.0
            if entries[names[stage]] is None:
                entries[names[stage]] = float(info.t[i])
        else:
            st_time += dt
    ok = s is not None and failed_at is None and bool(task.success(s)[0] > 0)
    up = float(R[-1, 2, 2]) if len(rows) else float("nan")
    return Stages(rows, seq, entries, ok, failed_at, float(turn), up, height_from)


# ---------------------------------------------------------------------------- metrics
def _rmse(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    ok = np.isfinite(d).all(axis=tuple(range(1, d.ndim)))
    if not ok.any():
        return np.full(d.shape[1:], np.nan)
    return np.sqrt(np.mean(d[ok] ** 2, axis=0))


def xcorr_lag(x: np.ndarray, y: np.ndarray, max_lag: int) -> tuple[int | None, float]:
    """The lag (samples) maximising the correlation of y shifted against x (y[i + lag] ~
    x[i]), within +-max_lag; None when a signal is flat (std < 1e-3) or the best lag is at
    the edge of the window (no peak inside it: a drift, not a delay)."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 * max_lag + 3 or x.std() < 1e-3 or y.std() < 1e-3:
        return None, float("nan")
    best, best_c = 0, -np.inf
    for lag in range(-max_lag, max_lag + 1):
        a = x[max(0, -lag) : len(x) - max(0, lag)]
        b = y[max(0, lag) : len(y) - max(0, -lag)]
        c = float(np.corrcoef(a, b)[0, 1])
        if c > best_c + 1e-12:
            best, best_c = lag, c
    return (None if abs(best) == max_lag else best), best_c


def _shift(a: np.ndarray, lag: int) -> np.ndarray:
    """out[i] = a[i + lag] (NaN beyond the ends)."""
    out = np.full_like(a, np.nan)
    n = len(a)
    if lag >= 0:
        out[: n - lag] = a[lag:]
    else:
        out[-lag:] = a[: n + lag]
    return out


def _legs(robot: RobotSpec) -> dict[str, list[int]]:
    legs: dict[str, list[int]] = {}
    for j, name in enumerate(robot.joint_names):
        legs.setdefault(name.split("_")[0], []).append(j)
    return legs


@dataclass
class Comparison:
    """Everything `compare` found; `summary` is what summary.json holds."""

    summary: dict
    t: np.ndarray  # time since the trigger (or the policy start), s
    log: Trace
    sim: Trace
    angles: tuple[np.ndarray, np.ndarray]  # (N,3) roll pitch yaw of log, sim
    stages: tuple[Stages, Stages]
    window: np.ndarray  # bool rows compared
    figures: list[str] = field(default_factory=list)


def compare(
    log_dir: str | Path, out_dir: str | Path | None = None, mode: str = "open-loop",
    randomization: str = "nominal", policy: str | None = None, legs: str = "FL",
    align: str = "trigger", window: str = "policy", log_contact_threshold: float | None = None,
    robot: str | None = None, task: str | None = None, figures: bool = True,
) -> Comparison:  # fmt: skip
    """Compare a deployment log with its simulation; writes summary.json, report.md and the
    figures into out_dir (if given)."""
    if align not in ("trigger", "xcorr") or window not in ("policy", "all"):
        raise CompareError(f"align {align!r}, window {window!r}: use trigger|xcorr, policy|all")
    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        raise CompareError(f"{log_dir} is not a directory")
    try:
        log = load_log(log_dir, robot or "go1")
    except DeployLogError as e:
        raise CompareError(str(e)) from None
    meta = log.meta
    warnings = list(log.warnings)
    rname = robot or meta.get("robot") or "go1"
    spec = get_robot(rname)
    if log.num_ticks < 2:
        why = f" ({'; '.join(warnings)})" if warnings else ""
        raise CompareError(f"{log_dir}: the log holds {log.num_ticks} readable tick row(s), "
                           f"nothing to compare{why}")  # fmt: skip
    if "q" not in log.ticks or log.ticks["q"].shape[1:] != (spec.num_joints,):
        raise CompareError(f"ticks.csv has no q columns for the {spec.num_joints} joints of "
                           f"{rname}")  # fmt: skip
    info = run_info(log)
    physics, notes = resolve_physics(randomization, meta)
    warnings += notes
    ppath = None
    if mode == "closed-loop":
        if info.k0 is None:
            warnings.append("the log has no policy phase: closed-loop is the logged commands")
        else:
            ppath, notes = _policy_path(meta, policy, log_dir)
            warnings += notes
    contract = (meta.get("policy") or {}).get("contract") or {}
    tname = task or meta.get("task") or contract.get("task")
    tk = get_task(tname) if tname else None
    sim_tr, extra = simulate(log, info, spec, physics, mode, ppath)
    if "policy_contract" in extra:
        c = extra.pop("policy_contract")
        sha = contract.get("checkpoint_sha256")
        if sha and c.checkpoint_sha256 and sha != c.checkpoint_sha256:
            warnings.append(f"policy {ppath} is not the logged one (checkpoint sha256 differs)")
        tk = tk or get_task(c.task)
    sim = extra.pop("sim")
    log_tr = log_trace(log)
    n = log.num_ticks
    # time axis: 0 at the trigger, else at the policy start, else at the first row
    ref = info.trigger_row if info.trigger_row is not None else info.k0
    t = info.t - info.t[ref if ref is not None else info.first]
    turn_axis = tk.turn_axis if tk is not None else 1
    ang_log, ang_sim = euler(log_tr.quat, turn_axis), euler(sim_tr.quat, turn_axis)
    rows = info.policy_rows.copy() if window == "policy" and info.k0 is not None else None
    if rows is None:
        if window == "policy":
            warnings.append("no policy phase in the log: every row compared")
        rows = np.zeros(n, dtype=bool)
        rows[info.first :] = True
    # alignment: shared ticks (the trigger); cross-correlation of the turn angle reported
    max_lag = int(round(XCORR_WINDOW_S / info.dt))
    sel = np.flatnonzero(rows)
    lag, peak = xcorr_lag(ang_log[sel, turn_axis], ang_sim[sel, turn_axis], max_lag)
    used = lag if align == "xcorr" and lag is not None else 0
    if align == "xcorr" and lag is None:
        warnings.append(
            "no cross-correlation peak within +-0.2 s (flat, short or drifting turn "
            "angle): no shift"
        )
    sim_al = Trace(*(_shift(getattr(sim_tr, f.name), used) for f in fields(Trace)))
    ang_sim_al = _shift(ang_sim, used)
    # metrics
    jn = list(spec.joint_names)
    rq = _rmse(log_tr.q[rows], sim_al.q[rows])
    rdq = _rmse(log_tr.dq[rows], sim_al.dq[rows])
    rang = _rmse(ang_log[rows], ang_sim_al[rows])
    # stages, from the same rules and the same height source for both traces
    thr_log = FOOT_CONTACT_N if log_contact_threshold is None else log_contact_threshold
    if log_tr.base_pos is not None:
        h_log, h_sim, h_from = log_tr.base_pos[:, 2], sim_tr.base_pos[:, 2], "base_pos"
    else:
        h_log = sim.foot_height(log_tr.q, log_tr.quat)
        h_sim = sim.foot_height(sim_tr.q, sim_tr.quat)
        h_from = "kinematic (base above the lowest foot)"
    if tk is not None:
        dec = int(round(float(contract.get("control_dt", 0.02)) / info.dt)) or 1
        st_log = derive_stages(tk, spec, info, log_tr, h_log, h_from, thr_log, dec)
        st_sim = derive_stages(tk, spec, info, sim_tr, h_sim, h_from, FOOT_CONTACT_N, dec)
        if used:
            st_sim.entries = {k: None if v is None else v - used * info.dt
                              for k, v in st_sim.entries.items()}  # fmt: skip
    else:
        warnings.append("no task in the log: stages and success not derived")
        st_log = st_sim = None
    tref = info.t[ref if ref is not None else info.first]
    last = int(np.flatnonzero(np.isfinite(log_tr.q).all(axis=1))[-1])

    def rel(v: float | None) -> float | None:
        return None if v is None else round(v - tref, 4)

    stages_json: dict[str, Any] = {}
    success_json: dict[str, Any] = {}
    if st_log is not None:
        stages_json = {
            "rule": "the task's transition rules; link contacts unknown (false) in both",
            "height_from": h_from,
            "foot_contact_threshold": {"log": thr_log, "sim": FOOT_CONTACT_N},
            "log": {k: rel(v) for k, v in st_log.entries.items()},
            "sim": {k: rel(v) for k, v in st_sim.entries.items()},
            "diff_s": {
                k: None if st_log.entries[k] is None or st_sim.entries[k] is None
                else round(st_sim.entries[k] - st_log.entries[k], 4)
                for k in tk.stages
            },
        }  # fmt: skip
        success_json = {
            "rule": tk.success.text,
            **{
                name: {"success": st.success, "turn_rad": round(st.turn, 4),
                       "upright_cos": round(st.upright, 4), "failed_at": rel(st.failed_at),
                       "last_stage": tk.stages[int(st.stage[-1])] if len(st.stage) else None}
                for name, st in (("log", st_log), ("sim", st_sim))
            },
            "same": st_log.success == st_sim.success,
        }  # fmt: skip
    if log.truncated:
        warnings.append(f"the log is incomplete: compared up to t = {t[last]:.3f} s "
                        f"(the last of {n} readable tick rows)")  # fmt: skip

    def r6(x: float) -> float | None:
        return None if not np.isfinite(x) else float(f"{float(x):.4g}")

    summary = {
        "log": str(log_dir),
        "mode": mode,
        "robot": rname,
        "task": tk.name if tk is not None else None,
        "backend": (meta.get("backend") or {}).get("name"),
        "randomization": randomization,
        "physics": asdict(physics),
        "policy": ppath,
        "truncated": bool(log.truncated),
        "warnings": warnings,
        "time": {
            "dt": info.dt,
            "zero": "trigger"
            if info.trigger_row is not None
            else "policy start"
            if info.k0 is not None
            else "first row",
            "window": window,
            "from_s": round(float(t[rows][0]), 4) if rows.any() else None,
            "to_s": round(float(t[rows][-1]), 4) if rows.any() else None,
            "samples": int(rows.sum()),
            "lockstep": info.lockstep,
            "trigger_s": rel(info.t[info.trigger_row]) if info.trigger_row is not None else None,
            "policy_start_s": rel(info.t[info.k0]) if info.k0 is not None else None,
        },  # fmt: skip
        "initial_state": {
            "row": extra["start_row"],
            "base_height": round(extra["start_height"], 4),
            "base_height_from": extra["base_height_from"],
        },  # fmt: skip
        "alignment": {
            "method": align,
            "shift_s": used * info.dt,
            "xcorr_lag_s": None if lag is None else lag * info.dt,  # > 0: the sim lags
            "xcorr_peak": r6(peak),
            "signal": "pitch" if turn_axis == 1 else "roll",
        },  # fmt: skip
        "rmse": {
            "q": dict(zip(jn, map(r6, rq), strict=True)),
            "dq": dict(zip(jn, map(r6, rdq), strict=True)),
            "q_mean": r6(np.nanmean(rq)),
            "dq_mean": r6(np.nanmean(rdq)),
            "roll": r6(rang[0]),
            "pitch": r6(rang[1]),
            "yaw": r6(rang[2]),
            "units": "rad, rad/s",
        },  # fmt: skip
        "stages": stages_json,
        "success": success_json,
    }
    if "policy_overruns" in extra:
        summary["policy_overruns_sim"] = extra["policy_overruns"]
    res = Comparison(summary, t, log_tr, sim_al, (ang_log, ang_sim_al), (st_log, st_sim), rows)
    if out_dir is not None:
        write_outputs(res, Path(out_dir), spec, tk, legs, info, figures)
    return res


def write_outputs(
    res: Comparison, out: Path, robot: RobotSpec, task: Task | None, legs: str, info: RunInfo,
    figures: bool = True,
) -> None:  # fmt: skip
    """summary.json, report.md and the figures."""
    out.mkdir(parents=True, exist_ok=True)
    all_legs = _legs(robot)
    want = list(all_legs) if legs == "all" else [x.strip() for x in legs.split(",")]
    unknown = [x for x in want if x not in all_legs]
    if unknown:
        raise CompareError(f"unknown leg(s) {unknown}; {robot.name} has {list(all_legs)} or all")
    if figures:
        from s2r.compare_plots import plot_leg

        for leg in want:
            name = f"compare_{leg}.png"
            plot_leg(out / name, res, leg, all_legs[leg], robot, task, info)
            res.figures.append(name)
    res.summary["figures"] = res.figures
    (out / "summary.json").write_text(json.dumps(res.summary, indent=1) + "\n")
    (out / "report.md").write_text(report_markdown(res.summary))
    np.savez_compressed(
        out / "sim_trace.npz", t=res.t, q=res.sim.q, dq=res.sim.dq, quat=res.sim.quat,
        foot_force=res.sim.foot_force, base_pos=res.sim.base_pos, rpy_log=res.angles[0],
        rpy_sim=res.angles[1],
    )  # fmt: skip


def _f(x: float | None, nd: int = 3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def report_markdown(s: dict) -> str:
    """The short Markdown report of one comparison."""
    r = s["rmse"]
    lines = [
        f"# Sim-to-real comparison: {Path(s['log']).name}",
        "",
        f"Log `{s['log']}` ({s['backend']} backend, robot {s['robot']}, task {s['task']}) "
        f"against the simulation in **{s['mode']}** mode, physics `{s['randomization']}`"
        + (f", policy `{s['policy']}`" if s["policy"] else "")
        + ".",
        f"Compared: {s['time']['window']} rows from {s['time']['from_s']} s to "
        f"{s['time']['to_s']} s ({s['time']['samples']} ticks, t = 0 at the "
        f"{s['time']['zero']}); alignment {s['alignment']['method']} (shift "
        f"{s['alignment']['shift_s']:.3f} s, cross-correlation lag of "
        f"{s['alignment']['signal']}: {s['alignment']['xcorr_lag_s']} s).",
        "",
    ]
    if s["warnings"]:
        lines += ["**Warnings**", ""] + [f"- {w}" for w in s["warnings"]] + [""]
    lines += [
        "## Errors (RMSE, log - simulation)",
        "",
        f"Mean over joints: q {_g(r['q_mean'])} rad, dq {_g(r['dq_mean'])} rad/s. "
        f"Body roll {_g(r['roll'])}, pitch {_g(r['pitch'])}, yaw {_g(r['yaw'])} rad.",
        "",
        "| joint | q (rad) | dq (rad/s) |",
        "|---|---|---|",
    ]
    lines += [f"| {j} | {_g(r['q'][j])} | {_g(r['dq'][j])} |" for j in r["q"]]
    st = s.get("stages") or {}
    if st:
        lines += ["", f"## Stages (entry time, s; height from {st['height_from']})", "",
                  "| stage | log | sim | sim - log |", "|---|---|---|---|"]  # fmt: skip
        for k in st["log"]:
            lines.append(f"| {k} | {_f(st['log'][k], 3)} | {_f(st['sim'][k], 3)} | "
                         f"{_f(st['diff_s'][k], 3)} |")  # fmt: skip
        su = s["success"]
        lines += ["", f"Success ({su['rule']}): log **{su['log']['success']}** (turn "
                  f"{su['log']['turn_rad']:.2f} rad, last stage {su['log']['last_stage']}), "
                  f"sim **{su['sim']['success']}** (turn {su['sim']['turn_rad']:.2f} rad, last "
                  f"stage {su['sim']['last_stage']})."]  # fmt: skip
    if s.get("figures"):
        lines += ["", "## Figures", ""]
        lines += [f"![{f}]({f})" for f in s["figures"]]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- command line
@click.command("compare")
@click.option("--log", "log_dir", required=True, help="Deployment log directory.")
@click.option("--out", "out_dir", required=True, help="Output directory (figures, JSON, report).")
@click.option(
    "--mode",
    default="open-loop",
    show_default=True,
    type=click.Choice(MODES),
    help="Replay the logged motor commands, or run the policy in simulation.",
)
@click.option(
    "--randomization",
    default="nominal",
    show_default=True,
    help="Simulation physics: nominal, log (a mock log's), or KEY=VALUE[,...] e.g. "
    "motor_strength=0.85,friction=0.3.",
)
@click.option("--policy", default=None, help="ONNX policy when the logged one is not found.")
@click.option("--legs", default="FL", show_default=True, help="FL, FR, RL, RR (comma list) or all.")
@click.option(
    "--align",
    default="trigger",
    show_default=True,
    type=click.Choice(["trigger", "xcorr"]),
    help="trigger: shared ticks; xcorr: also shift by the turn-angle correlation lag.",
)
@click.option(
    "--window",
    default="policy",
    show_default=True,
    type=click.Choice(["policy", "all"]),
    help="Rows the errors are computed over.",
)
@click.option(
    "--log-contact-threshold",
    default=None,
    type=float,
    help="Foot force of a contact in the log's units [default: 10 (N)].",
)
def compare_cmd(
    log_dir, out_dir, mode, randomization, policy, legs, align, window, log_contact_threshold
) -> None:
    """Compare a deployment log with the simulation of the same run (paper Fig. 4).

    Writes compare_<leg>.png (hip, thigh, knee and body roll/pitch; log solid, simulation
    dotted, stages shaded), summary.json and report.md into --out.
    """
    try:
        res = compare(
            log_dir,
            out_dir,
            mode,
            randomization,
            policy,
            legs,
            align,
            window,
            log_contact_threshold,
        )
    except (CompareError, ValueError) as e:
        raise click.ClickException(str(e)) from None
    s = res.summary
    for w in s["warnings"]:
        click.echo(f"warning: {w}", err=True)
    r = s["rmse"]
    click.echo(
        f"{s['mode']} vs {s['randomization']}: RMSE q {_g(r['q_mean'])} rad, dq "
        f"{_g(r['dq_mean'])} rad/s, roll {_g(r['roll'])}, pitch {_g(r['pitch'])}, "
        f"yaw {_g(r['yaw'])} rad over {s['time']['samples']} ticks"
    )
    if s.get("success"):
        su = s["success"]
        click.echo(f"success: log {su['log']['success']}, sim {su['sim']['success']}")
    click.echo(f"wrote {Path(out_dir) / 'report.md'}")
