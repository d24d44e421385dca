"""The batched stage-wise environment: N robots in one process on one physics engine.

Per control step (50 Hz): EMA action filter -> action delay buffer -> PD torques every physics
step (MuJoCo actuators, decimation 4 at dt 0.005) -> batched state -> stage rules, rewards,
costs, fails -> episode metrics -> reset of the finished envs only -> observations.
Every operation is an array operation over envs; the only Python loops run over substep
segments, terms, stages and randomization items.

Timing conventions (tests/test_env_control.py pins them): the PD target issued at control step
t is applied from physics step t*decimation + lag on (lag = the env's `action_lag`, physics
steps); contact forces and torques in the state are those MuJoCo computed in the last physics
step of the control period.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from randomization.config import RandomizationConfig
from randomization.sample import (
    ACTUATOR_ITEMS,
    PARAM_ITEMS,
    model_fields,
    resample,
    sample_params,
)
from s2r.engine import make_engine
from s2r.robots import ContactConfig, build_model, get_robot, joint_addresses, sensor_layout
from s2r.tasks import Task, get_task
from s2r.tasks.base import SimState, evaluate_stagewise

FOOT_CONTACT_N = 10.0
LINK_CONTACT_N = 1.0
FRAME_HISTORY_TEACHER = 3
FRAME_HISTORY_STUDENT = 10
TRIGGER_WINDOW_S = 0.2
# SimState fields that are not per-env rows
_SHARED_STATE_FIELDS = ("robot", "q_default", "q_min", "q_max")
# model fields that mj_setConst reads: writing them needs a set_const
_SETCONST_ITEMS = ("added_mass", "com_offset")


@dataclass
class EnvConfig:
    """Plain settings of a StageEnv."""

    task: str = "go1-backflip"
    num_envs: int = 256
    nthread: int = 2
    decimation: int = 4
    action_clip: float = 10.0
    ema: float = 0.5  # q* = ema (q0 + scale a) + (1 - ema) q*_prev
    contact: str = "elliptic"  # ContactConfig preset; runs saved before session 5: "fast"
    engine: str = "cpu"
    seed: int = 0
    teacher_history: int = FRAME_HISTORY_TEACHER
    student_history: int = FRAME_HISTORY_STUDENT
    # cap on the task's start_time range (s); None: the task's U[lo, hi]. A training
    # curriculum: a shorter wait puts more of the batch in the stages that are hard to learn
    start_time_max: float | None = None
    # passive joint damping of the model (see ContactConfig); None: the Menagerie's. Runs
    # saved before the option existed trained with the Menagerie's and load with None
    joint_damping: float | None = 0.0

    @classmethod
    def from_saved(cls, saved: dict, **overrides) -> EnvConfig:
        """The settings a checkpoint recorded (older ones: their physics), then `overrides`."""
        return cls(**{"joint_damping": None, **saved, **overrides})

    @classmethod
    def for_rollouts(cls, trained: dict, **overrides) -> EnvConfig:
        """A trained policy's env settings for evaluation or distillation: training-only
        curricula (start_time_max) off, then `overrides` applied."""
        return cls.from_saved(trained, start_time_max=None, **overrides)


def _zero(term) -> float:
    return 0.0


def _threshold(term) -> float:
    return term.threshold


def quat_to_rot(quat: np.ndarray) -> np.ndarray:
    """(n,4) wxyz unit quaternions -> (n,3,3) rotation matrices (body to world)."""
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    r = np.empty((len(quat), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def frame_names(num_joints: int) -> list[tuple[str, int]]:
    """The layout of one proprioceptive frame: (name, size) in order."""
    return [
        ("projected_gravity", 3),
        ("joint_pos", num_joints),
        ("joint_vel", num_joints),
        ("last_action", num_joints),
        ("command", 3),
    ]


def trigger_command(t_since_trigger: np.ndarray) -> np.ndarray:
    """The trigger one-hot [not triggered, within 0.2 s of the trigger, after].

    t_since_trigger is the time since the trigger stage (sit) was entered; NaN or negative
    means not triggered yet.
    """
    t = np.asarray(t_since_trigger, dtype=np.float64)
    out = np.zeros((len(t), 3))
    within = (t >= 0) & (t < TRIGGER_WINDOW_S)
    after = t >= TRIGGER_WINDOW_S
    out[:, 0] = ~(within | after)
    out[:, 1] = within
    out[:, 2] = after
    return out


class StageEnv:
    """N environments of one stage-wise task (see module docstring)."""

    def __init__(
        self,
        cfg: EnvConfig,
        randomization: RandomizationConfig | None = None,
        task: Task | None = None,
    ):
        self.cfg = cfg
        if cfg.num_envs < 1 or cfg.decimation < 1:
            raise ValueError("num_envs and decimation must be >= 1")
        if cfg.teacher_history > cfg.student_history:
            raise ValueError("teacher_history must not exceed student_history")
        self.task = task or get_task(cfg.task)
        self.robot = get_robot(self.task.robot)
        self.rand = (randomization or RandomizationConfig()).validate()
        contact = replace(ContactConfig.named(cfg.contact), joint_damping=cfg.joint_damping)
        self.model = build_model(self.robot, contact)
        self.base_body = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, self.robot.base_body
        )
        self.rand.check_mass(float(self.model.body_mass[self.base_body]))
        self.n = n = cfg.num_envs
        self.engine = make_engine(cfg.engine, self.model, n, cfg.nthread)
        self.rng = np.random.default_rng(cfg.seed)
        self.dt_phys = float(self.model.opt.timestep)
        self.dt = self.dt_phys * cfg.decimation
        self.max_steps = int(round(self.task.episode_s / self.dt))
        r = self.robot.arrays()
        self.q0, self.kp, self.kd = r["default_q"], r["kp"], r["kd"]
        self.q_min, self.q_max = r["q_min"], r["q_max"]
        self.J = self.robot.num_joints
        self.qadr, self.vadr = joint_addresses(self.model, self.robot)
        self.layout = sensor_layout(self.model, self.robot)
        self._contact_index()
        self._floor_geoms = self._collision_geoms()
        self.nominal = {
            "geom_friction": self.model.geom_friction.copy(),
            "geom_solref": self.model.geom_solref.copy(),
            "body_mass": self.model.body_mass.copy(),
            "body_ipos": self.model.body_ipos.copy(),
            "gravity": self.model.opt.gravity.copy(),
        }
        self._floor_mu = self._nominal_foot_friction()
        self.params = sample_params(self.rand, self.rng, n, self.J)
        self._fields = {
            name: self.engine.per_env(name)
            for name in (
                "geom_friction",
                "geom_solref",
                "body_mass",
                "body_ipos",
                "actuator_gainprm",
                "actuator_biasprm",
                "opt.gravity",
            )
        }
        self._apply_params(np.arange(n))
        self._schedule()
        # delay buffer of PD targets at control rate, newest last
        self.max_lag = int(max(self.params["action_lag"].max(), self.rand.action_lag.hi, 0))
        self.hist_len = -(-self.max_lag // cfg.decimation) + 1
        self.target_buf = np.zeros((n, self.hist_len, self.J))
        # per-env episode state
        self.stage = np.zeros(n, dtype=np.int64)
        self.step_count = np.zeros(n, dtype=np.int64)
        self.stage_steps = np.zeros(n, dtype=np.int64)
        self.start_time = np.zeros(n)
        self.trigger_time = np.full(n, np.nan)
        self.turn = np.zeros(n)
        self.half_turned = np.zeros(n, dtype=bool)
        self.command = np.zeros((n, 3))
        self.last_action = np.zeros((n, self.J))
        self.q_target = np.tile(self.q0, (n, 1))
        self.next_push = np.zeros(n)
        self.global_steps = 0  # control steps since creation (time without float drift)
        # a diverged simulation must not silently restart at qpos0: MuJoCo's auto-reset
        # zeroes its ctrl, _physics notices, the env ends that episode (info 'unstable')
        self._unstable = np.zeros(n, dtype=bool)
        nf = self.frame_dim
        # newest frame first, float32 as observed (the policy's input type)
        self.hist_student = np.zeros((n, cfg.student_history, nf), dtype=np.float32)
        self.stats = EpisodeStats(
            n, len(self.task.stages), self.task.num_rewards, self.task.num_costs
        )
        self.state: SimState | None = None
        self._fresh = np.zeros(n, dtype=bool)
        self.reset_all()

    # ------------------------------------------------------------------ sizes
    @property
    def frame_dim(self) -> int:
        return sum(s for _, s in frame_names(self.J))

    @property
    def privileged_dim(self) -> int:
        return 3 + 3 + 1 + len(self.robot.feet) + 2

    @property
    def teacher_obs_dim(self) -> int:
        return (
            self.frame_dim * self.cfg.teacher_history + self.privileged_dim + len(self.task.stages)
        )

    @property
    def student_obs_dim(self) -> int:
        return self.frame_dim * self.cfg.student_history

    def obs_layout(self, kind: str) -> list[tuple[str, int]]:
        """Names and sizes of the observation parts, in order ('teacher' or 'student')."""
        if kind not in ("teacher", "student"):
            raise ValueError(f"unknown observation kind {kind!r}; use 'teacher' or 'student'")
        frames = frame_names(self.J)
        hist = self.cfg.teacher_history if kind == "teacher" else self.cfg.student_history
        out = [(f"{name}[t-{k}]", size) for k in range(hist) for name, size in frames]
        if kind == "teacher":
            out += [
                ("lin_vel", 3),
                ("ang_vel", 3),
                ("height", 1),
                ("foot_contact", len(self.robot.feet)),
                ("friction", 1),
                ("restitution", 1),
                ("stage_onehot", len(self.task.stages)),
            ]
        return out

    # ------------------------------------------------------------ randomization
    def _schedule(self) -> None:
        """Group the enabled per-env parameters by their resample rule (Param.resample)."""
        r = self.rand
        on = [name for name in PARAM_ITEMS if getattr(r, name).enabled]
        self._reset_items = tuple(x for x in on if getattr(r, x).resample in ("reset", "interval"))
        self._interval_groups: list[tuple[float, tuple[str, ...], np.ndarray]] = []
        self._global_groups: list[list] = []  # [interval_s, names, next global time]
        for kind in ("interval", "global"):
            by_dt: dict[float, list[str]] = {}
            for x in on:
                p = getattr(r, x)
                if p.resample == kind:
                    by_dt.setdefault(float(p.interval_s), []).append(x)
            for dt, names in sorted(by_dt.items()):
                if kind == "interval":
                    self._interval_groups.append((dt, tuple(names), np.full(self.n, dt)))
                else:
                    self._global_groups.append([dt, tuple(names), dt])

    def _apply_params(self, ids: np.ndarray, names: tuple[str, ...] | None = None) -> None:
        """Write the parameters of envs `ids` into the per-env model (only `names` if given)."""
        if names is not None:
            if not set(names) & {"friction", "restitution", "added_mass", "com_offset"}:
                if set(names) & set(ACTUATOR_ITEMS):
                    self._write_actuators(ids)
                if "gravity_offset" in names:
                    self._write_gravity()
                return
        vals = model_fields(self.nominal, self.params, ids, self.base_body, self.kp, self.kd)
        for name, arr in vals.items():
            if name != "opt.gravity":
                self._fields[name][ids] = arr
        self._write_gravity()
        if names is None or set(names) & set(_SETCONST_ITEMS):
            self.engine.set_const(ids)

    def set_params(self, values: dict[str, np.ndarray | float], ids=None) -> None:
        """Set randomized parameters of envs `ids` (default all) and write them into the model,
        e.g. set_params({"friction": 0.1}) for an evaluation at one friction. The values hold
        until the item's own schedule resamples it (an item that is off never is)."""
        ids = np.arange(self.n) if ids is None else np.atleast_1d(np.asarray(ids))
        for name, v in values.items():
            if name not in self.params:
                raise ValueError(f"unknown parameter {name!r}; known: {', '.join(self.params)}")
            arr = self.params[name]
            if getattr(self.rand, name).resample == "global":
                arr[:] = np.broadcast_to(v, arr.shape[1:]) if arr.ndim > 1 else v
            else:
                arr[ids] = v
        if "action_lag" in values:
            self._grow_delay(int(self.params["action_lag"].max()))
        self._apply_params(ids if "gravity_offset" not in values else np.arange(self.n))

    def _grow_delay(self, lag: int) -> None:
        """Make the target buffer hold `lag` physics steps (older slots copy the oldest)."""
        need = -(-lag // self.cfg.decimation) + 1
        if need > self.hist_len:
            pad = np.repeat(self.target_buf[:, :1], need - self.hist_len, axis=1)
            self.target_buf = np.concatenate([pad, self.target_buf], axis=1)
            self.hist_len, self.max_lag = need, max(self.max_lag, lag)

    def _write_gravity(self) -> None:
        self._fields["opt.gravity"][:] = self.nominal["gravity"] + self.params["gravity_offset"]

    def _write_actuators(self, ids: np.ndarray) -> None:
        strength = self.params["motor_strength"][ids][:, None]
        gain = strength * self.kp * self.params["kp_factor"][ids][:, None]
        self._fields["actuator_gainprm"][ids, :, 0] = gain
        self._fields["actuator_biasprm"][ids, :, 1] = -gain
        self._fields["actuator_biasprm"][ids, :, 2] = (
            -strength * self.kd * self.params["kd_factor"][ids][:, None]
        )

    @property
    def global_time(self) -> float:
        """Simulated seconds since the env was made (the clock of 'global' items)."""
        return self.global_steps * self.dt

    def _periodic_randomization(self) -> None:
        # times at the start of this control step; the epsilon absorbs float rounding
        now = self.step_count * self.dt
        t = now + 1e-9
        for dt, names, nxt in self._interval_groups:
            due = np.flatnonzero(t >= nxt)
            if len(due):
                resample(self.rand, self.params, self.rng, due, names)
                self._apply_params(due, names)
                nxt[due] = now[due] + dt
        for group in self._global_groups:
            dt, names, nxt = group
            if self.global_time + 1e-9 >= nxt:
                everyone = np.arange(self.n)
                resample(self.rand, self.params, self.rng, everyone, names)
                self._apply_params(everyone, names)
                group[2] = self.global_time + dt
        p = self.rand.push
        if p.enabled:
            due = np.flatnonzero(t >= self.next_push)
            if len(due):
                self.engine.qvel[due, 0:2] += self.rng.uniform(p.lo, p.hi, size=(len(due), 2))
                self.next_push[due] = now[due] + p.interval_s

    # ------------------------------------------------------------------ resets
    def reset_all(self) -> dict[str, np.ndarray]:
        """Reset every env (a new episode everywhere) and return the first observation."""
        self._reset(np.arange(self.n))
        self._sim_state()
        return self.observe()

    def _collision_geoms(self) -> dict[str, np.ndarray]:
        """The robot's floor-colliding geoms, for the lowest point of a reset pose."""
        m = self.model
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        ids = np.flatnonzero(
            ((m.geom_contype != 0) | (m.geom_conaffinity != 0)) & (np.arange(m.ngeom) != floor)
        )
        return {"ids": ids, "type": m.geom_type[ids], "size": m.geom_size[ids]}

    def _nominal_foot_friction(self) -> float:
        """Friction of a foot-floor contact with friction randomization off (MuJoCo takes the
        larger coefficient of the two geoms)."""
        m = self.model
        mu = [m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor"), 0]]
        for foot in self.robot.feet:
            if foot.startswith("geom:"):
                mu.append(
                    m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, foot[5:]), 0]
                )
            else:
                body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, foot)
                sel = self._floor_geoms["ids"][m.geom_bodyid[self._floor_geoms["ids"]] == body]
                mu.append(m.geom_friction[sel, 0].min() if len(sel) else mu[0])
        return float(max(mu[0], min(mu[1:])))

    def _lowest_point(self, qpos: np.ndarray) -> np.ndarray:
        """(k,) world z of the lowest point of the robot's collision geoms at poses qpos."""
        g = self._floor_geoms
        xpos, xmat = self.engine.geom_poses(qpos)
        z, rz = xpos[:, g["ids"], 2], xmat[:, g["ids"], 2, :]  # rz: row z of each rotation
        size, typ = g["size"], g["type"]
        ext = np.broadcast_to(self.model.geom_rbound[g["ids"]], z.shape).copy()
        G = mujoco.mjtGeom
        az = np.abs(rz[..., 2])
        sel = typ == G.mjGEOM_SPHERE
        ext[:, sel] = size[sel, 0]
        sel = typ == G.mjGEOM_CAPSULE
        ext[:, sel] = size[sel, 0] + size[sel, 1] * az[:, sel]
        sel = typ == G.mjGEOM_CYLINDER
        ext[:, sel] = size[sel, 0] * np.sqrt(np.clip(1 - az[:, sel] ** 2, 0, 1)) + (
            size[sel, 1] * az[:, sel]
        )
        sel = typ == G.mjGEOM_BOX
        ext[:, sel] = np.sum(np.abs(rz[:, sel]) * size[sel], axis=-1)
        sel = typ == G.mjGEOM_ELLIPSOID
        ext[:, sel] = np.sqrt(np.sum((rz[:, sel] * size[sel]) ** 2, axis=-1))
        return (z - ext).min(axis=1)

    def _reset(self, ids: np.ndarray) -> None:
        """Reset only envs `ids`: state, randomization of reset items, episode bookkeeping."""
        k = len(ids)
        if k == 0:
            return
        rnd = self.rand
        if self._reset_items:
            resample(self.rand, self.params, self.rng, ids, self._reset_items)
            self._apply_params(ids, self._reset_items)
        scale = (
            self.rng.uniform(rnd.reset_joint_scale.lo, rnd.reset_joint_scale.hi, (k, self.J))
            if rnd.reset_joint_scale.enabled
            else np.ones((k, self.J))
        )
        qpos = np.tile(self.model.qpos0, (k, 1))
        qpos[:, 2] = self.robot.start_height
        qpos[:, 3:7] = (1.0, 0.0, 0.0, 0.0)
        q = np.clip(self.q0 * scale, self.robot.hard_q_min, self.robot.hard_q_max)
        qpos[:, self.qadr] = q
        # a scaled pose may reach below the floor at the nominal start height: lift it out
        qpos[:, 2] -= np.minimum(self._lowest_point(qpos), 0.0)
        qvel = np.zeros((k, self.model.nv))
        if rnd.reset_base_vel.enabled:  # linear and angular, per axis (as released)
            qvel[:, 0:6] = self.rng.uniform(rnd.reset_base_vel.lo, rnd.reset_base_vel.hi, (k, 6))
        ctrl = q - self.params["motor_offset"][ids]
        self.engine.reset(ids, qpos, qvel, ctrl)
        self.q_target[ids] = q
        self.target_buf[ids] = q[:, None, :]
        self.last_action[ids] = 0.0
        self.stage[ids] = 0
        self.step_count[ids] = 0
        self.stage_steps[ids] = 0
        self.turn[ids] = 0.0
        self.half_turned[ids] = False
        self.trigger_time[ids] = np.nan
        self._unstable[ids] = False
        lo, hi = self.task.start_time
        if self.cfg.start_time_max is not None:
            hi = max(lo, min(hi, self.cfg.start_time_max))
        self.start_time[ids] = self.rng.uniform(lo, hi, k)
        for dt, _, nxt in self._interval_groups:
            nxt[ids] = dt
        self.next_push[ids] = rnd.push.interval_s
        if self.task.command == "velocity":
            cmd = self.rng.uniform((-2, -1, -2), (2, 1, 2), (k, 3))
            cmd[np.linalg.norm(cmd, axis=1) < 0.5] = 0.0
            self.command[ids] = cmd
        else:
            self.command[ids] = trigger_command(np.full(k, np.nan))
        self.stats.reset(ids)
        self.hist_student[ids] = 0.0
        self._fresh[ids] = True

    # ------------------------------------------------------------------ physics
    def _physics(self) -> None:
        """Step physics one control period with per-substep delayed targets."""
        dec = self.cfg.decimation
        lag = self.params["action_lag"]  # (n,) physics steps
        # at substep k the active target was issued `back` control steps ago (0 = newest):
        # the newest t' with t' * dec + lag <= t * dec + k, i.e. back = ceil((lag - k) / dec)
        k = np.arange(dec)
        back = -np.floor_divide(k[None, :] - lag[:, None], dec)  # (n, dec)
        back = np.clip(back, 0, self.hist_len - 1)
        offset = self.params["motor_offset"]
        rows = np.arange(self.n)
        ctrl = self.engine.ctrl
        seg_start = 0
        for s in range(1, dec + 1):
            if s == dec or np.any(back[:, s] != back[:, seg_start]):
                idx = self.hist_len - 1 - back[:, seg_start]
                ctrl[:] = self.target_buf[rows, idx] - offset
                self.engine.step(s - seg_start)
                # MuJoCo's auto-reset of a diverged simulation zeroes its ctrl
                self._unstable |= ~ctrl.any(axis=1)
                seg_start = s

    def step(self, action: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance one control step. Returns obs, rewards (n,R), costs (n,C), dones, info."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.n, self.J):
            raise ValueError(f"action shape {action.shape} != ({self.n}, {self.J})")
        if not np.isfinite(action).all():
            raise ValueError("action contains NaN or inf")
        action = np.clip(action, -self.cfg.action_clip, self.cfg.action_clip)
        ema = self.cfg.ema
        self.q_target = ema * (self.q0 + self.robot.action_scale * action) + (1 - ema) * (
            self.q_target
        )
        self.target_buf[:, :-1] = self.target_buf[:, 1:]
        self.target_buf[:, -1] = self.q_target
        self.last_action = action
        self._periodic_randomization()
        self._physics()
        unstable = self._unstable | ~np.isfinite(self.engine.qpos).all(axis=1)
        self.step_count += 1
        self.stage_steps += 1
        self.global_steps += 1
        self._fresh[:] = False
        s = self._sim_state()
        task = self.task
        in_turn = None
        if task.turn_stages:
            in_turn = task.stage_mask(self.stage, task.turn_stages)
            # rotation progress in the task's turn stages
            self.turn += in_turn * task.turn_sign * s.ang_vel[:, task.turn_axis] * self.dt
            if task.half_turn_when is not None:
                self.half_turned |= in_turn & (task.half_turn_when(s) > 0)
        cache: dict = {}  # formulas shared by terms are evaluated once per step
        rewards = evaluate_stagewise(task.rewards, self.stage, s, task.stages, _zero, cache)
        costs = evaluate_stagewise(task.costs, self.stage, s, task.stages, _threshold, cache)
        failed = (task.fail(s) > 0) | unstable
        prev_stage = self.stage.copy()
        self._advance(s)
        self._update_command(s)
        advanced = self.stage != prev_stage
        timeout = (self.step_count >= self.max_steps) & ~failed
        done = failed | timeout
        self.stats.add(prev_stage, rewards, costs)
        info = {
            "stage_advanced": advanced,
            "failed": failed,
            "timeout": timeout,
            "unstable": unstable,
            "stage": prev_stage,
        }
        if done.any():
            ids = np.flatnonzero(done)
            success = (task.success(s)[ids] > 0) & timeout[ids]
            info["episodes"] = self.stats.finish(ids, success, failed[ids])
            # the terminal observation, for bootstrapping time-outs
            info["terminal_obs"] = self.observe(ids)
            self._reset(ids)
            self._refresh_state(ids)
        obs = self.observe()
        return obs, rewards, costs, done, info

    def _advance(self, s: SimState) -> None:
        """Apply at most one transition per env per step, in declaration order."""
        new, moved = self.task.advance(self.stage, s)
        self.stage[:] = new
        self.stage_steps[moved] = 0
        if self.task.command == "trigger":
            first = moved & (self.stage == self.task.trigger_index) & np.isnan(self.trigger_time)
            self.trigger_time[first] = s.t[first]
        s.stage = self.stage

    def _update_command(self, s: SimState) -> None:
        """The trigger one-hot follows the actual entry into the trigger stage."""
        if self.task.command == "trigger":
            self.command[:] = trigger_command(self.step_count * self.dt - self.trigger_time)
        s.command = self.command

    # ------------------------------------------------------------------ state/obs
    def _contact_index(self) -> None:
        """Columns of the per-sensor force norms for feet, calves, groups and their links."""
        m, lay = self.model, self.layout
        if not ((m.sensor_dim == 3).all() and (m.sensor_adr == 3 * np.arange(m.nsensor)).all()):
            raise ValueError("expected only 3-D contact force sensors in the training model")

        def cols(adrs) -> np.ndarray:
            return np.asarray(adrs, dtype=np.int64) // 3

        def per_link(links: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
            """Concatenated columns and each link's start, for a max per link (reduceat)."""
            order = np.concatenate([cols(a) for a in links])
            starts = np.cumsum([0] + [len(a) for a in links[:-1]])
            return order, starts

        self._feet_cols = cols(lay.groups["feet"])
        fg = self.robot.foot_link_group
        self._foot_link_cols = per_link(lay.links[fg]) if fg else None
        self._group_cols = {g: cols(a) for g, a in lay.groups.items() if g != "feet"}
        self._link_cols = {g: per_link(v) for g, v in lay.links.items() if g != "feet"}

    def _sim_state(self, ids: np.ndarray | None = None) -> SimState:
        """The batched state of all envs (kept as self.state), or of envs `ids` only."""
        eng = self.engine
        sel = slice(None) if ids is None else ids
        qpos, qvel = eng.qpos[sel], eng.qvel[sel]
        rot = quat_to_rot(qpos[:, 3:7])
        lin_body = np.einsum("nji,nj->ni", rot, qvel[:, 0:3])
        sd = eng.sensordata[sel].reshape(len(qpos), -1, 3)
        f = np.sqrt(np.einsum("nck,nck->nc", sd, sd))  # (n, sensors) contact force norms

        def link_max(order_starts) -> np.ndarray:
            order, starts = order_starts
            return np.maximum.reduceat(f[:, order], starts, axis=1)

        foot_f = f[:, self._feet_cols]
        foot_c, foot_t = foot_f > FOOT_CONTACT_N, foot_f > LINK_CONTACT_N
        if self._foot_link_cols is not None:  # feet or calves (SPEC §1)
            leg_f = link_max(self._foot_link_cols)
            foot_c |= leg_f > FOOT_CONTACT_N
            foot_t |= leg_f > LINK_CONTACT_N
        link_any = {g: (f[:, c] > LINK_CONTACT_N).any(axis=1) for g, c in self._group_cols.items()}
        link_each = {g: link_max(v) > LINK_CONTACT_N for g, v in self._link_cols.items()}
        t = self.step_count[sel] * self.dt
        sub = ids is not None
        s = SimState(
            height=qpos[:, 2].copy(),
            rot=rot,
            lin_vel=lin_body,
            ang_vel=qvel[:, 3:6].copy(),
            q=qpos[:, self.qadr],
            qd=qvel[:, self.vadr],
            tau=eng.actuator_force[sel].copy(),
            foot_contact=foot_c,
            foot_force=foot_f,
            link_contact=link_any,
            link_each=link_each,
            t=t,
            stage=self.stage[sel] if sub else self.stage,
            stage_time=self.stage_steps[sel] * self.dt,
            start_time=self.start_time[sel] if sub else self.start_time,
            turn=self.turn[sel] if sub else self.turn,
            command=self.command[sel] if sub else self.command,
            robot=self.robot,
            q_default=self.q0,
            q_min=self.q_min,
            q_max=self.q_max,
            half_turned=self.half_turned[sel] if sub else self.half_turned,
            foot_touch=foot_t,
        )
        if not sub:
            self.state = s
        return s

    def _refresh_state(self, ids: np.ndarray) -> None:
        """Recompute self.state for envs `ids` only (after their reset)."""
        full, part = self.state, self._sim_state(ids)
        for f in dataclasses.fields(SimState):
            if f.name in _SHARED_STATE_FIELDS:
                continue
            new = getattr(part, f.name)
            if isinstance(new, dict):
                for g, v in new.items():
                    getattr(full, f.name)[g][ids] = v
            else:  # every other field is an (n, ...) array of its own
                getattr(full, f.name)[ids] = new

    def _frame(self, s: SimState, ids: np.ndarray | slice) -> np.ndarray:
        """One proprioceptive frame as the robot measures it (with observation noise).

        The joint encoders read q + motor_offset: the offset is a calibration error that the
        PD law (torque = Kp (q* - (q + offset)) - Kd qd) and the policy both see.
        """
        k = len(s.height[ids])
        r = self.rand

        def noise(p, shape):
            return self.rng.uniform(p.lo, p.hi, shape) if p.enabled else 0.0

        g = s.gravity_b[ids] + noise(r.noise_gravity, (k, 3))
        q = s.q[ids] + self.params["motor_offset"][ids] - self.q0 + noise(r.noise_q, (k, self.J))
        qd = s.qd[ids] + noise(r.noise_qd, (k, self.J))
        return np.concatenate([g, q, qd, self.last_action[ids], s.command[ids]], axis=1)

    def observe(self, ids: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Teacher and student observations (float32); updates the history for all envs."""
        s = self.state if self.state is not None else self._sim_state()
        if ids is not None:  # a read-only look at some envs (terminal observations)
            frame = self._frame(s, ids)
            hist = np.concatenate([frame[:, None], self.hist_student[ids, :-1]], axis=1)
            return self._pack(s, ids, hist)
        frame = self._frame(s, slice(None))
        fresh = self._fresh
        self.hist_student[:, 1:] = self.hist_student[:, :-1]
        self.hist_student[:, 0] = frame
        if fresh.any():  # a fresh episode starts with its first frame repeated
            self.hist_student[fresh] = frame[fresh][:, None]
        return self._pack(s, slice(None), self.hist_student)

    def friction(self) -> np.ndarray:
        """(n,) the floor-contact friction coefficient of each env (the model's own if off)."""
        fr = self.params["friction"]
        return np.where(np.isnan(fr), self._floor_mu, fr)

    def _pack(self, s: SimState, ids, hist: np.ndarray) -> dict[str, np.ndarray]:
        n_t = self.cfg.teacher_history
        k = hist.shape[0]
        touch = s.foot_touch if s.foot_touch is not None else s.foot_contact
        priv = np.concatenate(
            [
                s.lin_vel[ids],
                s.ang_vel[ids],
                s.height[ids][:, None],
                touch[ids].astype(np.float64),
                self.friction()[ids][:, None],
                self.params["restitution"][ids][:, None],
            ],
            axis=1,
        )
        onehot = np.zeros((k, len(self.task.stages)), dtype=np.float32)
        onehot[np.arange(k), s.stage[ids]] = 1.0
        teacher = np.concatenate(
            [hist[:, :n_t].reshape(k, -1), priv, onehot], axis=1, dtype=np.float32
        )
        student = hist.reshape(k, -1)
        if np.shares_memory(student, self.hist_student):
            student = student.copy()  # the caller keeps it; the history moves on
        return {"teacher": teacher, "student": student}


class EpisodeStats:
    """Per-env running episode metrics; `finish` returns those of the finished episodes."""

    def __init__(self, n: int, nstage: int, nrew: int, ncost: int):
        self.stage_steps = np.zeros((n, nstage))
        self.returns = np.zeros((n, nrew))
        self.cost_sums = np.zeros((n, ncost))
        self.length = np.zeros(n)

    def reset(self, ids: np.ndarray) -> None:
        self.stage_steps[ids] = 0
        self.returns[ids] = 0
        self.cost_sums[ids] = 0
        self.length[ids] = 0

    def add(self, stage: np.ndarray, rewards: np.ndarray, costs: np.ndarray) -> None:
        self.stage_steps[np.arange(len(stage)), stage] += 1
        self.returns += rewards
        self.cost_sums += costs
        self.length += 1

    def finish(self, ids: np.ndarray, success: np.ndarray, failed: np.ndarray) -> dict:
        length = self.length[ids]
        return {
            "stage_fraction": self.stage_steps[ids] / length[:, None],
            "returns": self.returns[ids].copy(),
            "mean_costs": self.cost_sums[ids] / length[:, None],
            "length": length.copy(),
            "success": success.copy(),
            "failed": failed.copy(),
        }
