"""Simulator benchmark: the full env against MuJoCo alone on the same model and threads."""

from __future__ import annotations

import resource
import time

import mujoco
import mujoco.batch
import numpy as np

from randomization.config import RandomizationConfig
from s2r.env import EnvConfig, StageEnv


def bench_sim(
    task: str,
    num_envs: int,
    seconds: float,
    nthread: int = 2,
    randomization: RandomizationConfig | None = None,
    contact: str = "fast",
    action_std: float = 0.5,
    seed: int = 0,
) -> dict:
    """Env control steps/s (physics, PD, obs, rewards, costs, stages, resets) vs raw MuJoCo.

    Both halves run in this process, alternating in rounds so they see the same machine
    load; the raw half steps a plain `mujoco.batch.Batch` of the same model and per-env
    parameters from the env's current states with the same controls, `decimation` physics
    steps per control step in one call.
    """
    env = StageEnv(
        EnvConfig(task=task, num_envs=num_envs, nthread=nthread, contact=contact, seed=seed),
        randomization,
    )
    rng = np.random.default_rng(seed)
    raw = mujoco.batch.Batch(env.model, num_envs, nthread)
    raw_qpos, raw_qvel, raw_ctrl = raw.bind("qpos"), raw.bind("qvel"), raw.bind("ctrl")
    # the same per-env physics (randomized friction, masses, gains, gravity) as the env
    for name, values in env._fields.items():
        raw.expand(name)[:] = values
    raw.set_const()
    env_time = raw_time = 0.0
    env_steps = raw_steps = 0
    rounds = max(2, int(seconds // 2))
    per_round = seconds / 2 / rounds
    # warm-up: settle past the first resets and let the code paths load
    for _ in range(10):
        env.step(rng.normal(0, action_std, (num_envs, env.J)))
    for _ in range(rounds):
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < per_round:
            env.step(rng.normal(0, action_std, (num_envs, env.J)))
            env_steps += num_envs
        env_time += time.perf_counter() - t0
        raw_qpos[:] = env.engine.qpos
        raw_qvel[:] = env.engine.qvel
        raw_ctrl[:] = env.engine.ctrl
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < per_round:
            raw.step(None, env.cfg.decimation)
            raw_steps += num_envs
        raw_time += time.perf_counter() - t0
    env_rate = env_steps / env_time
    raw_rate = raw_steps / raw_time
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "task": task,
        "envs": num_envs,
        "threads": nthread,
        "contact": contact,
        "randomization": "custom" if randomization else "wtw",
        "env_steps_per_s": round(env_rate, 1),
        "raw_steps_per_s": round(raw_rate, 1),
        "ratio": round(env_rate / raw_rate, 3),
        "physics_steps_per_s": round(raw_rate * env.cfg.decimation, 1),
        "max_rss_mb": round(rss_mb, 1),
        "mujoco": mujoco.__version__,
    }
