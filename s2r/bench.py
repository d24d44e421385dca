"""Simulator benchmark: the full env against MuJoCo alone on the same physics and threads."""

from __future__ import annotations

import resource
import time

import mujoco
import mujoco.batch
import numpy as np

from randomization.config import RandomizationConfig
from s2r.env import EnvConfig, StageEnv
from s2r.robots import ContactConfig, build_model, get_robot, joint_addresses


class _Recorder:
    """Wraps an engine's step and logs (qpos, qvel, ctrl, nstep) before every call."""

    def __init__(self, engine):
        self.engine, self.log = engine, []
        self._step = engine.step
        engine.step = self.step

    def step(self, nstep: int, ids=None) -> None:
        e = self.engine
        self.log.append((e.qpos.copy(), e.qvel.copy(), e.ctrl.copy(), nstep))
        self._step(nstep, ids)


def bench_sim(
    task: str,
    num_envs: int,
    seconds: float,
    nthread: int = 2,
    randomization: RandomizationConfig | None = None,
    contact: str = "elliptic",
    action_std: float = 0.5,
    seed: int = 0,
) -> dict:
    """Env control steps/s (physics, PD, obs, rewards, costs, stages, resets) vs raw MuJoCo.

    Both halves run in this process, alternating in rounds so they see the same machine
    load. The raw half replays the physics the env just ran on a plain `mujoco.batch.Batch`
    with the same per-env model fields: the same states (resets and pushes included), the
    same controls and the same step calls; only the env's Python is missing, so `ratio` is
    the env's own cost. `raw_const_ctrl_steps_per_s` is the older baseline: the env's last
    states stepped with their controls held, `decimation` steps in one call (robots at
    rest are cheaper to simulate, so it is not the same physics).
    """
    env = StageEnv(
        EnvConfig(task=task, num_envs=num_envs, nthread=nthread, contact=contact, seed=seed),
        randomization,
    )
    rng = np.random.default_rng(seed)
    raw = mujoco.batch.Batch(env.model, num_envs, nthread)
    raw_qpos, raw_qvel, raw_ctrl = raw.bind("qpos"), raw.bind("qvel"), raw.bind("ctrl")
    raw_fields = {name: raw.expand(name) for name in env._fields}

    def sync_fields() -> None:  # the env's per-env physics (friction, masses, gains, gravity)
        for name, values in env._fields.items():
            raw_fields[name][:] = values
        raw.set_const()

    env_time = raw_time = const_time = 0.0
    env_steps = raw_steps = const_steps = 0
    rounds = max(2, int(seconds // 2))
    per_round = seconds / 2 / rounds
    # warm-up: settle past the first resets and let the code paths load
    for _ in range(10):
        env.step(rng.normal(0, action_std, (num_envs, env.J)))
    for r in range(rounds):
        sync_fields()
        rec = _Recorder(env.engine)
        t0 = time.perf_counter()
        n = 0
        while time.perf_counter() - t0 < per_round:
            env.step(rng.normal(0, action_std, (num_envs, env.J)))
            n += 1
        env_time += time.perf_counter() - t0
        env.engine.step = rec._step
        env_steps += n * num_envs
        # replay: writing the state before each call reproduces resets and pushes
        t0 = time.perf_counter()
        for qpos, qvel, ctrl, nstep in rec.log:
            raw_qpos[:] = qpos
            raw_qvel[:] = qvel
            raw_ctrl[:] = ctrl
            raw.step(None, nstep)
        raw_time += time.perf_counter() - t0
        raw_steps += n * num_envs
        if r == 0:  # the held-controls baseline, one short round
            eng = env.engine
            raw_qpos[:], raw_qvel[:], raw_ctrl[:] = eng.qpos, eng.qvel, eng.ctrl
            t0 = time.perf_counter()
            for _ in range(n):
                raw.step(None, env.cfg.decimation)
            const_time += time.perf_counter() - t0
            const_steps += n * num_envs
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
        "raw_const_ctrl_steps_per_s": round(const_steps / const_time, 1),
        "max_rss_mb": round(rss_mb, 1),
        "mujoco": mujoco.__version__,
    }


def bench_contact(
    robot: str = "go1",
    contact: str | ContactConfig = "elliptic",
    mode: str = "stand",
    num_envs: int = 256,
    seconds: float = 3.0,
    nthread: int = 2,
    seed: int = 0,
) -> dict:
    """Raw physics steps/s of one contact preset on a standing or a falling robot.

    stand: every robot holds its default pose with the PD (after settling); fall: every robot
    is dropped from 0.6 m with a random orientation and spin, takes new random PD targets
    each control step, and is dropped again every second (impacts, body contacts, rolling).
    """
    spec = get_robot(robot)
    cc = ContactConfig.named(contact) if isinstance(contact, str) else contact
    model = build_model(spec, cc)
    qadr, _ = joint_addresses(model, spec)
    q0 = np.asarray(spec.default_q)
    batch = mujoco.batch.Batch(model, num_envs, nthread)
    qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
    ncon = batch.bind("ncon")
    rng = np.random.default_rng(seed)

    def drop() -> None:
        batch.reset(None, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        qpos[:, qadr] = q0
        ctrl[:] = q0
        if mode == "stand":
            qpos[:, 2] = spec.start_height + 0.02
        else:
            quat = rng.normal(size=(num_envs, 4))
            qpos[:, 2] = 0.6 if spec.name == "go1" else 1.6
            qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
            qvel[:, 3:6] = rng.uniform(-6, 6, (num_envs, 3))
        batch.forward(None)

    drop()
    batch.step(None, 200)  # settle (stand) / first impacts (fall)
    steps, t_phys, c_phys, t0, last_drop, con = 0, 0.0, 0.0, time.perf_counter(), 0, []
    while time.perf_counter() - t0 < seconds:
        if mode == "fall":
            ctrl[:] = q0 + rng.normal(0, 0.5, (num_envs, len(q0)))
            if steps - last_drop >= 200:  # every simulated second
                drop()
                last_drop = steps
        t1, c1 = time.perf_counter(), time.process_time()
        batch.step(None, 4)
        t_phys += time.perf_counter() - t1
        c_phys += time.process_time() - c1
        steps += 4
        con.append(float(ncon.mean()))
    return {
        "robot": robot,
        "contact": contact if isinstance(contact, str) else repr(contact),
        "mode": mode,
        "envs": num_envs,
        "threads": nthread,
        "physics_steps_per_s": round(steps * num_envs / t_phys, 1),
        # CPU seconds of this process: with nthread 1, the cost per step whatever else runs
        "physics_steps_per_cpu_s": round(steps * num_envs / max(c_phys, 1e-9), 1),
        "mean_contacts": round(float(np.mean(con)), 1),
        "height": round(float(qpos[:, 2].mean()), 3),
    }


def _main() -> None:
    """python -m s2r.bench [--robot go1] [--repeat 3]: the contact-preset table as JSON lines.

    Every (mode, preset) runs `repeat` times, interleaved, and reports the best run (the
    least disturbed by other processes on the machine) and the median. On a shared machine
    run it with --threads 1 and read physics_steps_per_cpu_s.
    """
    import argparse
    import json
    from dataclasses import replace

    ap = argparse.ArgumentParser(prog="python -m s2r.bench")
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    presets = {
        "elliptic": "elliptic",
        "fast": "fast",
        "fast-4-iterations": replace(ContactConfig(), iterations=4),
        "menagerie": "menagerie",
    }
    runs: dict[tuple[str, str], list[dict]] = {}
    for _ in range(args.repeat):
        for mode in ("stand", "fall"):
            for label, preset in presets.items():
                res = bench_contact(args.robot, preset, mode, args.envs, args.seconds, args.threads)
                runs.setdefault((mode, label), []).append(res)
    for (_mode, label), rs in runs.items():
        rates = [r["physics_steps_per_s"] for r in rs]
        cpu = [r["physics_steps_per_cpu_s"] for r in rs]
        out = dict(rs[0], contact=label, physics_steps_per_s=max(rates))
        out["median_physics_steps_per_s"] = float(np.median(rates))
        out["physics_steps_per_cpu_s"] = float(np.median(cpu))
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _main()
