"""Evaluation of teachers and students: one episode per env, metrics, Fig. 3 plot, video."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from randomization.config import RandomizationConfig
from s2r.env import EnvConfig, StageEnv
from teacher.checkpoint import build_actor, load_checkpoint


class PolicyRunner:
    """Deterministic actions from a teacher or student network, recurrent state included."""

    def __init__(self, ckpt: dict, n: int):
        self.net = build_actor(ckpt)
        self.kind = ckpt["kind"]
        self.recurrent = ckpt["arch"] == "gru"
        self.h = self.net.initial_state(n) if self.recurrent else None

    @torch.no_grad()
    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        x = torch.from_numpy(obs[self.kind if self.kind == "student" else "teacher"])
        if self.recurrent:
            a, self.h = self.net(x, self.h)
        else:
            a = self.net(x)
        return a.numpy()

    def reset(self, done: np.ndarray) -> None:
        if self.recurrent and done.any():
            self.h[:, torch.from_numpy(done)] = 0.0


def rollout_episodes(
    ckpt: dict,
    episodes: int,
    rand: RandomizationConfig,
    seed: int = 1,
    num_envs: int | None = None,
    record_env: int | None = 0,
    nthread: int = 2,
) -> tuple[dict, dict | None]:
    """Run until each env finished one episode; returns (metrics, trace of env record_env)."""
    n = num_envs or episodes
    ecfg = EnvConfig.for_rollouts(ckpt["env"], num_envs=n, seed=seed, nthread=nthread)
    env = StageEnv(ecfg, rand)
    policy = PolicyRunner(ckpt, n)
    obs = env.reset_all()
    finished = np.zeros(n, dtype=bool)
    results: list[dict] = []
    trace: dict[str, list] | None = (
        {k: [] for k in ("t", "height", "rot", "stage", "contacts", "qpos")}
        if record_env is not None
        else None
    )
    for _ in range(env.max_steps + 1):
        obs, _, _, done, info = env.step(policy(obs))
        if trace is not None and not finished[record_env] and not done[record_env]:
            s = env.state
            k = record_env
            trace["t"].append(float(len(trace["t"]) * env.dt))
            trace["height"].append(float(s.height[k]))
            trace["rot"].append(s.rot[k].copy())
            trace["stage"].append(int(info["stage"][k]))
            cont = [*s.foot_contact[k].tolist()] + [
                bool(s.link_contact[g][k]) for g in env.layout.groups if g != "feet"
            ]
            trace["contacts"].append(cont)
            trace["qpos"].append(env.engine.qpos[k].copy())
        if "episodes" in info:
            ids = np.flatnonzero(done)
            ep = info["episodes"]
            new = ~finished[ids]
            if new.any():
                results.append({k: v[new] for k, v in ep.items()})
            finished[ids] = True
        policy.reset(done)
        if finished.sum() >= episodes:
            break
    merged = {k: np.concatenate([r[k] for r in results])[:episodes] for k in results[0]}
    thr = np.array([c.threshold for c in env.task.costs])
    frac = merged["stage_fraction"].mean(0)
    metrics = {
        "task": env.task.name,
        "kind": ckpt["kind"],
        "arch": ckpt["arch"],
        "episodes": int(len(merged["success"])),
        "success_rate": float(merged["success"].mean()),
        "fail_rate": float(merged["failed"].mean()),
        "stage_fractions": {st: float(f) for st, f in zip(env.task.stages, frac, strict=True)},
        "constraint_satisfaction": {
            c.name: float((merged["mean_costs"][:, j] <= c.threshold).mean())
            for j, c in enumerate(env.task.costs)
        },
        "mean_costs": {
            c.name: float(merged["mean_costs"][:, j].mean()) for j, c in enumerate(env.task.costs)
        },
        "thresholds": {c.name: float(t) for c, t in zip(env.task.costs, thr, strict=True)},
        "returns": {
            r.name: float(merged["returns"][:, i].mean()) for i, r in enumerate(env.task.rewards)
        },
        "mean_episode_s": float(merged["length"].mean() * env.dt),
        "train_step": int(ckpt.get("step", 0)),
    }
    if trace is not None:
        trace["stages"] = list(env.task.stages)
        trace["contact_names"] = [f"foot{i}" for i in range(len(env.robot.feet))] + [
            g for g in env.layout.groups if g != "feet"
        ]
        trace["robot"] = env.robot
        trace["turn_axis"] = env.task.turn_axis
        trace["dt"] = env.dt
    return metrics, trace


def plot_episode(trace: dict, path: str) -> None:
    """The paper's Fig. 3 for one episode: height, roll/pitch, contact raster, stage bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s2r.compare import euler_from_rot

    t = np.asarray(trace["t"])
    # unwrapped angles, in an order whose turn angle stays continuous through a flip
    ang = euler_from_rot(np.asarray(trace["rot"]), trace.get("turn_axis", 1))
    roll, pitch = ang[:, 0], ang[:, 1]
    stage = np.asarray(trace["stage"])
    cont = np.asarray(trace["contacts"], dtype=float)
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    colors = plt.cm.Pastel1(np.arange(len(trace["stages"])))
    for a in ax[:2]:
        start = 0
        for i in range(1, len(stage) + 1):
            if i == len(stage) or stage[i] != stage[start]:
                a.axvspan(t[start], t[min(i, len(t) - 1)], color=colors[stage[start]], lw=0)
                start = i
    ax[0].plot(t, trace["height"], "k")
    ax[0].set_ylabel("base height [m]")
    ax[1].plot(t, roll, label="roll")
    ax[1].plot(t, pitch, label="pitch")
    ax[1].set_ylabel("angle [rad]")
    ax[1].legend(loc="upper right")
    ax[2].imshow(
        1 - cont.T,
        aspect="auto",
        cmap="gray",
        interpolation="nearest",
        extent=(t[0], t[-1], len(trace["contact_names"]) - 0.5, -0.5),
        vmin=0,
        vmax=1,
    )
    ax[2].set_yticks(range(len(trace["contact_names"])), trace["contact_names"])
    ax[2].set_xlabel("time [s] (contact: black)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colors[i]) for i in range(len(colors))]
    ax[0].legend(handles, trace["stages"], loc="upper right", ncol=len(colors), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_video(trace: dict, path: str, width: int = 320, height: int = 240) -> str:
    """Render the recorded episode offscreen with the Menagerie model (visual meshes)."""
    import mujoco

    from s2r.robots import menagerie_scene

    model = mujoco.MjModel.from_xml_path(str(menagerie_scene(trace["robot"])))
    data = mujoco.MjData(model)
    frames = []
    renderer = mujoco.Renderer(model, height, width)
    try:
        cam = mujoco.MjvCamera()
        cam.distance, cam.elevation, cam.azimuth = 1.6, -15.0, 90.0
        for k, qpos in enumerate(trace["qpos"]):
            if k % 2:  # 25 fps
                continue
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            cam.lookat[:] = data.qpos[:3]
            renderer.update_scene(data, cam)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return _write_mp4(frames, path, fps=int(round(1 / trace["dt"] / 2)))


def _write_mp4(frames: list[np.ndarray], path: str, fps: int) -> str:
    """Write frames as MP4 (ffmpeg) or, without ffmpeg, as a GIF; returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.animation as anim
    import matplotlib.pyplot as plt

    h, w = frames[0].shape[:2]
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.axis("off")
    im = ax.imshow(frames[0])
    writer = anim.FFMpegWriter(fps=fps) if anim.FFMpegWriter.isAvailable() else None
    if writer is None:  # no ffmpeg: write an animated GIF beside the requested name
        path = str(Path(path).with_suffix(".gif"))
        writer = anim.PillowWriter(fps=fps)
    with writer.saving(fig, path, dpi=100):
        for f in frames:
            im.set_data(f)
            writer.grab_frame()
    plt.close(fig)
    return path


def evaluate(
    checkpoint: str,
    episodes: int,
    rand: RandomizationConfig,
    seed: int = 1,
    num_envs: int | None = None,
    video: str | None = None,
    plot: str | None = None,
) -> dict:
    """Metrics of `episodes` episodes of a teacher or student checkpoint."""
    ckpt = load_checkpoint(checkpoint)
    metrics, trace = rollout_episodes(ckpt, episodes, rand, seed, num_envs)
    if plot:
        plot_episode(trace, plot)
        metrics["plot"] = plot
    if video:
        metrics["video"] = render_video(trace, video)
    return metrics
