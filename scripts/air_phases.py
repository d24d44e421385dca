"""Air-phase statistics of a back-flip teacher: how long it flies, how far it turns, how high.

    python scripts/air_phases.py CHECKPOINT [--stochastic] [--envs 256] [--steps 500]

Runs the teacher (deterministic, or with the training's action noise of std 1) on wtw
randomization (or --randomization NAME) and prints, over every air phase that ended: its
duration, the turn angle when it ended, whether the half turn was reached, and the highest
base height. A diagnosis aid for a teacher that lifts off but does not flip yet.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from randomization.config import load_randomization
from s2r.env import EnvConfig, StageEnv
from teacher.checkpoint import build_actor, load_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--stochastic", action="store_true", help="add N(0, 1) action noise")
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--randomization", default="wtw", help="preset name or JSON file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = load_checkpoint(args.checkpoint, kind="teacher")
    actor = build_actor(ck)
    ecfg = EnvConfig.for_rollouts(ck["env"], num_envs=args.envs, nthread=1, seed=args.seed)
    env = StageEnv(ecfg, load_randomization(args.randomization))
    air = env.task.stage_index("air")
    obs = env.reset_all()
    n = env.n
    air_t, top = np.zeros(n), np.zeros(n)
    flying = np.zeros(n, dtype=bool)
    dur, turn, half, high = [], [], [], []
    offs = np.cumsum([0] + [size for _, size in env.obs_layout("teacher")])
    names = [name for name, _ in env.obs_layout("teacher")]
    k = names.index("foot_contact")
    fc = slice(offs[k], offs[k + 1])
    feet_down = []  # foot contacts (FR, FL, RR, RL) at a touch-down that failed
    lift = []  # at take-off: world v_z, body w_y, turn so far, height, pitch of x_B
    for _ in range(args.steps):
        with torch.no_grad():
            a = actor(torch.from_numpy(obs["teacher"]))
            if args.stochastic:
                a = a + torch.randn_like(a)
        turn0, half0 = env.turn.copy(), env.half_turned.copy()
        obs, _, _, done, info = env.step(a.numpy())
        now = info["stage"] == air
        up = np.flatnonzero(now & ~flying & ~done)  # took off this step
        if len(up):
            st = env.state
            vz = np.einsum("nj,nj->n", st.rot[up, 2, :], st.lin_vel[up])  # world z velocity
            pitch = np.arcsin(np.clip(st.rot[up, 2, 0], -1, 1))  # nose-up angle of x_B
            lift += np.stack(
                [vz, st.ang_vel[up, 1], env.turn[up], st.height[up], pitch], 1
            ).tolist()
        air_t[now] += env.dt
        top[now] = np.maximum(top[now], env.state.height[now])
        ended = np.flatnonzero(flying & (~now | done))
        dur += air_t[ended].tolist()
        turn += turn0[ended].tolist()
        half += half0[ended].tolist()
        high += top[ended].tolist()
        if "terminal_obs" in info:
            done_ids = np.flatnonzero(done)
            term = info["terminal_obs"]["teacher"]
            for k, i in enumerate(done_ids):
                if flying[i] and info["failed"][i]:
                    feet_down.append(term[k, fc] > 0.5)
        air_t[ended], top[ended] = 0.0, 0.0
        flying = now & ~done
    if not dur:
        print("no air phase ended")
        return
    d, t = np.array(dur), np.array(turn)
    print(f"air phases {len(d)}: duration mean {d.mean():.3f} s, max {d.max():.3f} s")
    print(
        f"turn at the end: mean {t.mean():.2f} rad, max {t.max():.2f};",
        f"half turn reached {np.mean(half):.3f}",
    )
    if feet_down:
        fd = np.array(feet_down, dtype=float)
        print(f"feet down at a failed touch-down (FR FL RR RL): {np.round(fd.mean(0), 2)}")
    if lift:
        L = np.array(lift)
        print(
            f"at take-off ({len(L)}): world v_z {L[:, 0].mean():.2f} m/s",
            f"(max {L[:, 0].max():.2f}),",
            f"w_y {L[:, 1].mean():.2f} rad/s (min {L[:, 1].min():.2f}),",
            f"turn {L[:, 2].mean():.2f} rad, height {L[:, 3].mean():.3f} m,",
            f"pitch {L[:, 4].mean():.2f} rad",
        )
    print(f"highest base: mean {np.mean(high):.3f} m, max {np.max(high):.3f} m")
    print(
        "duration histogram [0,.05,.1,.2,.3,.5,1] s:",
        np.histogram(d, [0, 0.05, 0.1, 0.2, 0.3, 0.5, 1])[0],
    )
    print(
        "turn histogram [-1,0,.5,1,1.5,2,3,4,7] rad:",
        np.histogram(t, [-1, 0, 0.5, 1, 1.5, 2, 3, 4, 7])[0],
    )


if __name__ == "__main__":
    main()
