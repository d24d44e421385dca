"""The batched stage-wise environment: N robots in one process on one physics engine.

Per control step (50 Hz): EMA action filter -> action delay buffer -> PD torques every physics
step (MuJoCo actuators, decimation 4 at dt 0.005) -> batched state -> stage rules, rewards,
costs, fails -> episode metrics -> reset of the finished envs only -> observations.
Every operation is an array operation over envs; the only Python loops run over substep
segments, terms and stages.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from randomization.config import RandomizationConfig
from randomization.sample import INTERVAL_ITEMS, model_fields, resample, sample_params
from s2r.engine import make_engine
from s2r.robots import ContactConfig, build_model, get_robot, joint_addresses, sensor_layout
from s2r.tasks import Task, get_task
from s2r.tasks.base import SimState, evaluate_stagewise

FOOT_CONTACT_N = 10.0
LINK_CONTACT_N = 1.0
FRAME_HISTORY_TEACHER = 3
FRAME_HISTORY_STUDENT = 10


@dataclass
class EnvConfig:
    """Plain settings of a StageEnv."""

    task: str = "go1-backflip"
    num_envs: int = 256
    nthread: int = 2
    decimation: int = 4
    action_clip: float = 10.0
    ema: float = 0.5  # q* = ema (q0 + scale a) + (1 - ema) q*_prev
    contact: str = "fast"
    engine: str = "cpu"
    seed: int = 0
    teacher_history: int = FRAME_HISTORY_TEACHER
    student_history: int = FRAME_HISTORY_STUDENT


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


def trigger_command(t_since_start: np.ndarray) -> np.ndarray:
    """The back-flip trigger one-hot: [not triggered, within 0.2 s of the trigger, after]."""
    out = np.zeros((len(t_since_start), 3))
    out[:, 0] = t_since_start <= 0
    out[:, 1] = (t_since_start > 0) & (t_since_start <= 0.2)
    out[:, 2] = t_since_start > 0.2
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
        self.task = task or get_task(cfg.task)
        self.robot = get_robot(self.task.robot)
        self.rand = (randomization or RandomizationConfig()).validate()
        self.model = build_model(self.robot, ContactConfig.named(cfg.contact))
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
        self.base_body = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, self.robot.base_body
        )
        self.rand.check_mass(float(self.model.body_mass[self.base_body]))
        self.nominal = {
            "geom_friction": self.model.geom_friction.copy(),
            "geom_solref": self.model.geom_solref.copy(),
            "body_mass": self.model.body_mass.copy(),
            "body_ipos": self.model.body_ipos.copy(),
            "gravity": self.model.opt.gravity.copy(),
        }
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
        # delay buffer of PD targets at control rate, newest last
        self.max_lag = int(max(self.params["action_lag"].max(), self.rand.action_lag.hi))
        self.hist_len = self.max_lag // cfg.decimation + 2
        self.target_buf = np.zeros((n, self.hist_len, self.J))
        # per-env episode state
        self.stage = np.zeros(n, dtype=np.int64)
        self.step_count = np.zeros(n, dtype=np.int64)
        self.stage_steps = np.zeros(n, dtype=np.int64)
        self.start_time = np.zeros(n)
        self.turn = np.zeros(n)
        self.command = np.zeros((n, 3))
        self.last_action = np.zeros((n, self.J))
        self.q_target = np.tile(self.q0, (n, 1))
        self.next_interval = np.zeros(n)
        self.next_push = np.zeros(n)
        self.next_gravity = 0.0
        self.global_time = 0.0
        nf = self.frame_dim
        self.hist_student = np.zeros((n, cfg.student_history, nf))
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
    def _apply_params(self, ids: np.ndarray) -> None:
        vals = model_fields(self.nominal, self.params, ids, self.base_body, self.kp, self.kd)
        for name, arr in vals.items():
            if name == "opt.gravity":  # global: every env
                self._fields[name][:] = self.nominal["gravity"] + self.params["gravity_offset"]
            else:
                self._fields[name][ids] = arr
        self.engine.set_const(ids)

    def _periodic_randomization(self) -> None:
        t = self.step_count * self.dt
        due = np.flatnonzero(t >= self.next_interval)
        if len(due):
            resample(self.rand, self.params, self.rng, due, INTERVAL_ITEMS)
            self._write_actuators(due)
            self.next_interval[due] = t[due] + self.rand.motor_strength.interval_s
        g = self.rand.gravity_offset
        if g.enabled and self.global_time >= self.next_gravity:
            resample(self.rand, self.params, self.rng, np.arange(self.n), ("gravity_offset",))
            self._fields["opt.gravity"][:] = self.nominal["gravity"] + self.params["gravity_offset"]
            self.next_gravity = self.global_time + g.interval_s
        p = self.rand.push
        if p.enabled:
            due = np.flatnonzero(t >= self.next_push)
            if len(due):
                self.engine.qvel[due, 0:2] += self.rng.uniform(p.lo, p.hi, size=(len(due), 2))
                self.next_push[due] = t[due] + p.interval_s

    def _write_actuators(self, ids: np.ndarray) -> None:
        strength = self.params["motor_strength"][ids][:, None]
        gain = strength * self.kp * self.params["kp_factor"][ids][:, None]
        self._fields["actuator_gainprm"][ids, :, 0] = gain
        self._fields["actuator_biasprm"][ids, :, 1] = -gain
        self._fields["actuator_biasprm"][ids, :, 2] = (
            -strength * self.kd * self.params["kd_factor"][ids][:, None]
        )

    # ------------------------------------------------------------------ resets
    def reset_all(self) -> dict[str, np.ndarray]:
        self._reset(np.arange(self.n))
        return self.observe()

    def _reset(self, ids: np.ndarray) -> None:
        """Reset only envs `ids`: state, randomization of reset items, episode bookkeeping."""
        k = len(ids)
        if k == 0:
            return
        rnd = self.rand
        resample(self.rand, self.params, self.rng, ids, INTERVAL_ITEMS)
        self._write_actuators(ids)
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
        qvel = np.zeros((k, self.model.nv))
        if rnd.reset_base_vel.enabled:
            qvel[:, 0:3] = self.rng.uniform(rnd.reset_base_vel.lo, rnd.reset_base_vel.hi, (k, 3))
        self.engine.reset(ids, qpos, qvel)
        self.engine.ctrl[ids] = q
        self.q_target[ids] = q
        self.target_buf[ids] = q[:, None, :]
        self.last_action[ids] = 0.0
        self.stage[ids] = 0
        self.step_count[ids] = 0
        self.stage_steps[ids] = 0
        self.turn[ids] = 0.0
        lo, hi = self.task.start_time
        self.start_time[ids] = self.rng.uniform(lo, hi, k)
        self.next_interval[ids] = rnd.motor_strength.interval_s
        self.next_push[ids] = rnd.push.interval_s
        if self.task.command == "velocity":
            cmd = self.rng.uniform((-2, -1, -2), (2, 1, 2), (k, 3))
            cmd[np.linalg.norm(cmd, axis=1) < 0.5] = 0.0
            self.command[ids] = cmd
        self.stats.reset(ids)
        self.hist_student[ids] = 0.0
        self._fresh[ids] = True

    # ------------------------------------------------------------------ physics
    def _physics(self) -> None:
        """Step physics one control period with per-substep delayed targets."""
        dec = self.cfg.decimation
        lag = self.params["action_lag"]  # (n,) physics steps
        # at substep k the active target was issued `back` control steps ago (0 = newest)
        k = np.arange(dec)
        back = -np.floor_divide(k[None, :] - lag[:, None], dec) - 1  # (n, dec), >= 0
        back = np.clip(back, 0, self.hist_len - 1)
        offset = self.params["motor_offset"]
        seg_start = 0
        for s in range(1, dec + 1):
            if s == dec or np.any(back[:, s] != back[:, seg_start]):
                idx = self.hist_len - 1 - back[:, seg_start]
                self.engine.ctrl[:] = self.target_buf[np.arange(self.n), idx] - offset
                self.engine.step(s - seg_start)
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
        self.step_count += 1
        self.stage_steps += 1
        self.global_time += self.dt
        self._fresh[:] = False
        s = self._sim_state()
        # rotation progress in the task's turn stages
        if self.task.turn_stages:
            spin_mask = self.task.stage_mask(self.stage, self.task.turn_stages)
            self.turn += (
                spin_mask * self.task.turn_sign * s.ang_vel[:, self.task.turn_axis] * (self.dt)
            )
            s.turn = self.turn
        task = self.task
        rewards = evaluate_stagewise(task.rewards, self.stage, s, task.stages, lambda t: 0.0)
        costs = evaluate_stagewise(task.costs, self.stage, s, task.stages, lambda t: t.threshold)
        failed = task.fail(s) > 0
        # a diverged simulation (MuJoCo reset it after a bad qpos/qvel/qacc) ends its episode
        # with neutral rewards and costs: the state it reports is not a consequence of physics
        diverged = self.engine.diverged()
        if diverged.any():
            rewards[diverged] = 0.0
            costs[diverged] = [c.threshold for c in task.costs]
            failed |= diverged
        prev_stage = self.stage.copy()
        self._advance(s)
        advanced = self.stage != prev_stage
        timeout = (self.step_count >= self.max_steps) & ~failed
        done = failed | timeout
        self.stats.add(prev_stage, rewards, costs)
        info = {
            "stage_advanced": advanced,
            "failed": failed,
            "timeout": timeout,
            "stage": prev_stage,
        }
        if done.any():
            ids = np.flatnonzero(done)
            success = np.zeros(self.n, dtype=bool)
            success[ids] = (task.success(s)[ids] > 0) & timeout[ids]
            info["episodes"] = self.stats.finish(ids, success[ids], failed[ids])
            # the terminal observation, for bootstrapping time-outs
            info["terminal_obs"] = self.observe(ids)
            self._reset(ids)
            self.state = self._sim_state()
        obs = self.observe()
        return obs, rewards, costs, done, info

    def _advance(self, s: SimState) -> None:
        """Apply at most one transition per env per step, in declaration order."""
        moved = np.zeros(self.n, dtype=bool)
        for tr in self.task.transitions:
            src, dst = self.task.stage_index(tr.src), self.task.stage_index(tr.dst)
            cand = (self.stage == src) & ~moved
            if not cand.any():
                continue
            go = cand & (tr.when(s) > 0)
            self.stage[go] = dst
            moved |= go
        self.stage_steps[moved] = 0
        s.stage = self.stage

    # ------------------------------------------------------------------ state/obs
    def _sim_state(self) -> SimState:
        eng = self.engine
        qpos, qvel = eng.qpos, eng.qvel
        rot = quat_to_rot(qpos[:, 3:7])
        lin_world = qvel[:, 0:3]
        lin_body = np.einsum("nji,nj->ni", rot, lin_world)
        sd = eng.sensordata
        lay = self.layout.groups

        def force(adrs: list[int]) -> np.ndarray:
            idx = np.asarray(adrs)[:, None] + np.arange(3)[None, :]
            return np.linalg.norm(sd[:, idx], axis=2)  # (n, len)

        foot_f = force(lay["feet"])
        link_each = {g: force(a) > LINK_CONTACT_N for g, a in lay.items() if g != "feet"}
        link_any = {g: v.any(axis=1) for g, v in link_each.items()}
        t = self.step_count * self.dt
        if self.task.command == "trigger":
            self.command = trigger_command(t - self.start_time)
        s = SimState(
            height=qpos[:, 2].copy(),
            rot=rot,
            lin_vel=lin_body,
            ang_vel=qvel[:, 3:6].copy(),
            q=qpos[:, self.qadr],
            qd=qvel[:, self.vadr],
            tau=eng.actuator_force.copy(),
            foot_contact=foot_f > FOOT_CONTACT_N,
            foot_force=foot_f,
            link_contact=link_any,
            link_each=link_each,
            t=t,
            stage=self.stage,
            stage_time=self.stage_steps * self.dt,
            start_time=self.start_time,
            turn=self.turn,
            command=self.command,
            robot=self.robot,
            q_default=self.q0,
            q_min=self.q_min,
            q_max=self.q_max,
        )
        self.state = s
        return s

    def _frame(self, s: SimState, ids: np.ndarray | slice) -> np.ndarray:
        """One proprioceptive frame as the robot measures it (with observation noise)."""
        k = len(s.height[ids])
        r = self.rand

        def noise(p, shape):
            return self.rng.uniform(p.lo, p.hi, shape) if p.enabled else 0.0

        g = s.gravity_b[ids] + noise(r.noise_gravity, (k, 3))
        q = s.q[ids] - self.q0 + noise(r.noise_q, (k, self.J))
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

    def _pack(self, s: SimState, ids, hist: np.ndarray) -> dict[str, np.ndarray]:
        n_t = self.cfg.teacher_history
        k = hist.shape[0]
        fr = self.params["friction"][ids]
        fr = np.where(np.isnan(fr), self.nominal["geom_friction"][0, 0], fr)
        priv = np.concatenate(
            [
                s.lin_vel[ids],
                s.ang_vel[ids],
                s.height[ids][:, None],
                s.foot_contact[ids].astype(np.float64),
                fr[:, None],
                self.params["restitution"][ids][:, None],
            ],
            axis=1,
        )
        onehot = np.zeros((k, len(self.task.stages)))
        onehot[np.arange(k), s.stage[ids]] = 1.0
        teacher = np.concatenate([hist[:, :n_t].reshape(k, -1), priv, onehot], axis=1)
        student = hist.reshape(k, -1)
        return {"teacher": teacher.astype(np.float32), "student": student.astype(np.float32)}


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
