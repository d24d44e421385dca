"""The teacher training loop: collect, update, log (CSV + TensorBoard), checkpoint, resume."""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from randomization.config import RandomizationConfig
from s2r.env import EnvConfig, StageEnv
from teacher.algorithms import AlgoConfig, MultiObjectivePPO, Rollout, StageRewardNormalizer
from teacher.checkpoint import atomic_write_bytes, load_checkpoint, save_checkpoint


class EpisodeLog:
    """Accumulates finished episodes between log lines."""

    def __init__(self, nstage: int, ncost: int):
        self.nstage, self.ncost = nstage, ncost
        self.clear()

    def clear(self) -> None:
        self.frac, self.success, self.costs, self.ret, self.n = [], [], [], [], 0

    def add(self, ep: dict) -> None:
        self.frac.append(ep["stage_fraction"])
        self.success.append(ep["success"])
        self.costs.append(ep["mean_costs"])
        self.ret.append(ep["returns"])
        self.n += len(ep["success"])

    def summary(self) -> dict[str, float] | None:
        if self.n == 0:
            return None
        frac = np.concatenate(self.frac).mean(0)
        out = {"episodes": self.n, "success_rate": float(np.concatenate(self.success).mean())}
        out.update({f"stage{i}": float(f) for i, f in enumerate(frac)})
        c = np.concatenate(self.costs).mean(0)
        out.update({f"ep_cost{j}": float(v) for j, v in enumerate(c)})
        r = np.concatenate(self.ret).mean(0)
        out.update({f"ep_return{i}": float(v) for i, v in enumerate(r)})
        return out


class TrainConfigError(ValueError):
    """A training setting that does not fit the task (named in the message)."""


def trace_cuts(
    failed: np.ndarray,
    advanced: np.ndarray,
    rn: np.ndarray,
    cost: np.ndarray,
    gamma: float,
    stage_credit: bool,
    fail_rn: np.ndarray | None = None,
    chain: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reward cut, reward bootstrap, cost bootstrap) of one step, before time-outs.

    A fail ends both traces: cost charge c/(1-gamma); reward bootstrap fail_rn/(1-gamma), the
    normalized per-step reward of the dead state (None: 0). With stage credit a stage change
    credits the step's normalized reward r/(1-gamma); a fail is never credited. With chain
    (the released code) the reward trace goes on into the next stage after the credit;
    without, it ends there and each stage sees only its own rewards.
    """
    credited = advanced & ~failed
    cut_r = failed | credited if stage_credit and not chain else failed.copy()
    boot_r = np.zeros_like(rn)
    boot_c = np.zeros_like(cost)
    boot_c[failed] = cost[failed] / (1 - gamma)
    if fail_rn is not None:
        boot_r[failed] = fail_rn[failed] / (1 - gamma)
    if stage_credit:
        boot_r[credited] = rn[credited] / (1 - gamma)
    return cut_r, boot_r, boot_c


def dead_state_reward(norm: StageRewardNormalizer, stage: np.ndarray, clip: float) -> np.ndarray:
    """Normalized per-step reward of a failed env: the raw reward 0 in its stage's units, never
    above the stage mean (so a fail never pays in a term whose raw reward is negative)."""
    z0 = norm(stage, np.zeros((len(stage), norm.mean.shape[1])), clip)
    return np.minimum(z0, 0.0)


class TbLog:
    """TensorBoard scalars of the same rows as the CSV; a no-op when tensorboard is missing."""

    def __init__(self, logdir: Path, purge_step: int | None = None):
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.w = SummaryWriter(str(logdir), purge_step=purge_step)
        except Exception:  # tensorboard missing: the CSV still has everything
            self.w = None

    def write(self, row: dict, step: int) -> None:
        if self.w is None:
            return
        for k, v in row.items():
            if isinstance(v, (int, float)) and k not in ("step", "update"):
                self.w.add_scalar(k, v, step)

    def close(self) -> None:
        if self.w is not None:
            self.w.close()


class CsvLog:
    """Append-only CSV, flushed every row; on resume rows past the checkpoint are dropped."""

    def __init__(self, path: Path, resume_step: int | None):
        self.path = path
        self.fields: list[str] | None = None
        if resume_step is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f)]
            keep = [r for r in rows if r.get("step") and int(float(r["step"])) <= resume_step]
            if rows:
                self.fields = list(rows[0].keys())
                buf = (
                    ",".join(self.fields)
                    + "\n"
                    + "".join(",".join(r[k] for k in self.fields) + "\n" for r in keep)
                )
                atomic_write_bytes(path, buf.encode())
        elif path.exists():
            path.unlink()
        self.f = open(path, "a", newline="")

    def write(self, row: dict) -> None:
        if self.fields is None:
            self.fields = list(row.keys())
            self.f.write(",".join(self.fields) + "\n")
        elif any(k not in self.fields for k in row):  # a new column: rewrite the header
            self.f.close()
            with open(self.path, newline="") as f:
                old = list(csv.DictReader(f))
            self.fields += [k for k in row if k not in self.fields]
            buf = (
                ",".join(self.fields)
                + "\n"
                + "".join(",".join(r.get(k) or "" for k in self.fields) + "\n" for r in old)
            )
            atomic_write_bytes(self.path, buf.encode())
            self.f = open(self.path, "a", newline="")
        self.f.write(",".join(_fmt(row.get(k, "")) for k in self.fields) + "\n")
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def progress_bar(total: int, initial: int, enabled: bool) -> tqdm:
    """The env-step progress bar of training and distillation (steps/s, postfix metrics)."""
    return tqdm(
        total=total,
        initial=initial,
        unit="step",
        unit_scale=True,
        disable=not enabled,
        dynamic_ncols=True,
    )


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _settings_from(
    saved: dict, env_overrides: dict, algo_overrides: dict, rand: RandomizationConfig | None
) -> tuple[EnvConfig, AlgoConfig, RandomizationConfig]:
    """A checkpoint's env, algorithm and randomization settings, with the given ones on top."""
    env_cfg = EnvConfig.from_saved(saved["env"], **env_overrides)
    algo_cfg = AlgoConfig(
        **{
            "stage_trace": "cut",  # runs from before the option had the cut trace
            **saved["algo_cfg"],
            "hidden": tuple(saved["algo_cfg"]["hidden"]),
            **algo_overrides,
        }
    )
    return env_cfg, algo_cfg, rand or RandomizationConfig.from_dict(saved["randomization"])


def train_teacher(
    out: str | os.PathLike,
    env_cfg: EnvConfig,
    algo_cfg: AlgoConfig,
    rand: RandomizationConfig,
    total_steps: int,
    rollout_steps: int = 24,
    checkpoint_every_s: float = 120.0,
    resume: bool = False,
    torch_threads: int = 2,
    progress: bool = True,
    stop_after_s: float | None = None,
    resume_overrides: dict | None = None,
    reset_reward_norm: bool = False,
    resume_env_overrides: dict | None = None,
    resume_randomization: RandomizationConfig | None = None,
    resume_expect: dict | None = None,
    init_from: str | Path | None = None,
) -> dict:
    """Train a teacher into `out`; with resume=True continue from out/checkpoint.pt
    (reset_reward_norm: forget the resumed reward statistics; resume_randomization: replace
    the run's randomization; resume_expect: CLI flag -> value that must match the run's task,
    algo, envs or seed).

    init_from: branch a new run in `out` from another run's checkpoint: its networks,
    normalizers, optimizers, env physics and step counter, with `algo_cfg.algo`, `env_cfg.seed`
    and the given overrides (resume_overrides, resume_env_overrides, resume_randomization)
    instead of the checkpoint's, fresh RNGs and a new train.csv."""
    torch.set_num_threads(torch_threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = base = None
    if init_from is not None:
        if resume:
            raise TrainConfigError("give either resume or init_from, not both")
        if (out / "checkpoint.pt").exists():
            raise TrainConfigError(f"{out} already holds a run; resume it or choose a new out")
        base = load_checkpoint(init_from, kind="teacher")
        if base["env"]["task"] != env_cfg.task:
            raise TrainConfigError(
                f"{init_from} is a {base['env']['task']} run, not {env_cfg.task}"
            )
        env_cfg, algo_cfg, rand = _settings_from(
            base,
            {"seed": env_cfg.seed, "nthread": env_cfg.nthread, **(resume_env_overrides or {})},
            {**(resume_overrides or {}), "algo": algo_cfg.algo},
            resume_randomization,
        )
    if resume:
        state = load_checkpoint(out / "checkpoint.pt", kind="teacher")
        have = {
            "task": state["env"]["task"],
            "algo": state["algo_cfg"]["algo"],
            "envs": state["env"]["num_envs"],
            "seed": state["env"]["seed"],
        }
        for flag, want in (resume_expect or {}).items():
            if have[flag] != want:
                raise TrainConfigError(
                    f"{out}/checkpoint.pt is a run with --{flag} {have[flag]}, not {want}: "
                    "--resume continues a run as it was (start a new --out for another)"
                )
        env_cfg, algo_cfg, rand = _settings_from(
            state, resume_env_overrides or {}, resume_overrides or {}, resume_randomization
        )
        total_steps = max(total_steps, state["step"])
    env = StageEnv(env_cfg, rand)
    task = env.task
    names = [r.name for r in task.rewards]
    unknown = set(algo_cfg.preference_overrides) - set(names)
    if unknown:
        raise TrainConfigError(
            f"preference for unknown reward term(s) {sorted(unknown)}; have {names}"
        )
    pref = np.array([algo_cfg.preference_overrides.get(r.name, r.preference) for r in task.rewards])
    thr = np.array([c.threshold for c in task.costs])
    learner = MultiObjectivePPO(
        algo_cfg, env.teacher_obs_dim, env.J, len(task.stages), pref, thr, task.cost_defined()
    )
    if algo_cfg.symmetry > 0:
        from teacher.symmetry import Mirror

        if task.robot != "go1":
            raise TrainConfigError(f"the symmetry loss is defined for the Go1, not {task.robot}")
        learner.set_mirror(Mirror(env.obs_layout("teacher"), env.J))
    step, update = 0, 0
    start = state if state is not None else base  # a resumed run or a branch point
    if start is not None:
        learner.load_state_dict(start["learner"])
        if reset_reward_norm:
            learner.rew_norm.reset()
        step, update = start["step"], start["update"]
    if state is not None:  # a resumed run goes on with its RNG streams; a branch is seeded
        torch.set_rng_state(state["torch_rng"])
        env.rng.bit_generator.state = state["env_rng"]
    else:
        torch.manual_seed(env_cfg.seed)
    meta = {
        "task": task.name,
        "robot": task.robot,
        "algo": algo_cfg.algo,
        "env": asdict(env_cfg),
        "algo_cfg": algo_cfg.to_dict(),
        "randomization": rand.to_dict(),
        "stages": list(task.stages),
        "rewards": [r.name for r in task.rewards],
        "costs": [c.name for c in task.costs],
        "thresholds": thr.tolist(),
        "preferences": pref.tolist(),
        "ppo_cost_weights": learner.ppo_cost_w.tolist(),
        "init_from": None if init_from is None else {"checkpoint": str(init_from), "step": step},
        "obs_layout": env.obs_layout("teacher"),
    }
    atomic_write_bytes(out / "config.json", json.dumps(meta, indent=1).encode())
    log = CsvLog(out / "train.csv", step if state is not None else None)
    tb = TbLog(out / "tb", step if state is not None else None)  # purge in step units
    N, T = env.n, rollout_steps
    ro = Rollout(T, N, env.teacher_obs_dim, env.J, learner.nrew, learner.ncost)
    eplog = EpisodeLog(len(task.stages), learner.ncost)
    gamma = algo_cfg.gamma
    chain = algo_cfg.stage_trace == "chain"  # the reward trace goes on across stage changes
    obs = torch.from_numpy(env.reset_all()["teacher"])
    t_start = time.time()
    last_ckpt = time.time()
    bar = progress_bar(total_steps, step, progress)

    def save(path: Path) -> None:
        save_checkpoint(
            path,
            {
                "kind": "teacher",
                "arch": "mlp",
                "task": task.name,
                "robot": task.robot,
                "obs_kind": "teacher",
                "obs_dim": env.teacher_obs_dim,
                "act_dim": env.J,
                "hidden": list(algo_cfg.hidden),
                "frame_dim": env.frame_dim,
                "actor": learner.actor.state_dict(),
                "env": asdict(env_cfg),
                "algo_cfg": algo_cfg.to_dict(),
                "randomization": rand.to_dict(),
                "learner": learner.state_dict(),
                "step": step,
                "update": update,
                "torch_rng": torch.get_rng_state(),
                "env_rng": env.rng.bit_generator.state,
                "obs_layout": env.obs_layout("teacher"),
            },
        )

    sim_time = 0.0
    try:
        while step < total_steps:
            t0 = time.time()
            for t in range(T):
                learner.update_normalizers(obs)
                a, logp, v_r, v_c = learner.act(obs)
                ts = time.time()
                nobs, rew, cost, done, info = env.step(a.numpy())
                sim_time += time.time() - ts
                stage = info["stage"]
                # a diverged simulation's rewards stay out of the statistics (and are clipped)
                learner.rew_norm.update(stage, rew, ~info["unstable"])
                rn = learner.rew_norm(stage, rew, algo_cfg.reward_clip)
                if chain:  # released: 0.1 z + 0.1, in std units; the dead state earns 0
                    rn = rn + 1.0
                ro.obs[t], ro.actions[t], ro.logp[t] = obs, a, logp
                ro.v_r[t], ro.v_c[t] = v_r, v_c
                ro.costs[t] = torch.from_numpy(cost).float()
                ro.stage[t] = torch.from_numpy(stage)
                ro.failed[t] = torch.from_numpy(info["failed"])
                failed, done_f = info["failed"], done.astype(np.float32)
                fail_rn = None  # the dead state's value, only where an env failed
                if not chain and algo_cfg.fail_reward == "raw_zero" and failed.any():
                    fail_rn = dead_state_reward(learner.rew_norm, stage, algo_cfg.reward_clip)
                cut_r, boot_r, boot_c = trace_cuts(
                    failed,
                    info["stage_advanced"],
                    rn,
                    cost,
                    gamma,
                    algo_cfg.stage_credit,
                    fail_rn,
                    chain,
                )
                if info["timeout"].any():  # bootstrap time-outs from the terminal state
                    sel = info["timeout"][np.flatnonzero(done)]
                    tv_r, tv_c = learner.values(
                        torch.from_numpy(info["terminal_obs"]["teacher"][sel])
                    )
                    ids = np.flatnonzero(info["timeout"])
                    boot_r[ids] += tv_r.numpy()
                    boot_c[ids] += tv_c.numpy()
                ro.rewards[t] = torch.from_numpy(rn).float()
                ro.cut_r[t] = torch.from_numpy((cut_r | done).astype(np.float32))
                ro.cut_c[t] = torch.from_numpy(done_f)
                ro.boot_r[t] = torch.from_numpy(boot_r).float()
                ro.boot_c[t] = torch.from_numpy(boot_c).float()
                if "episodes" in info:
                    eplog.add(info["episodes"])
                obs = torch.from_numpy(nobs["teacher"])
            ro.v_r[T], ro.v_c[T] = learner.values(obs)
            t1 = time.time()
            stats = learner.update(ro)
            t2 = time.time()
            step += N * T
            update += 1
            row = {
                "step": step,
                "update": update,
                "wall_s": round(time.time() - t_start, 2),
                "steps_per_s": N * T / (t2 - t0),
                "collect_s": t1 - t0,
                "update_s": t2 - t1,
            }
            row.update(stats)
            summ = eplog.summary()
            if summ is not None:
                row.update(summ)
            eplog.clear()
            log.write(row)
            tb.write(row, step)
            bar.update(N * T)
            post = {"sps": f"{row['steps_per_s']:.0f}"}
            if summ is not None:
                post["succ"] = f"{summ['success_rate']:.2f}"
                post["stages"] = "/".join(
                    f"{summ[f'stage{i}']:.2f}" for i in range(len(task.stages))
                )
            post["Jc"] = "/".join(f"{stats[f'J_C{j}']:.3f}" for j in range(learner.ncost))
            bar.set_postfix(post)
            if time.time() - last_ckpt > checkpoint_every_s:
                save(out / "checkpoint.pt")
                last_ckpt = time.time()
            if stop_after_s is not None and time.time() - t_start > stop_after_s:
                break
    finally:
        bar.close()
        log.close()
        tb.close()
    save(out / "checkpoint.pt")
    return {"step": step, "update": update, "wall_s": time.time() - t_start, "sim_s": sim_time}
