"""Teacher -> student distillation with the paper's alternating-action DAgger schedule.

SPEC §5: the teacher alone acts for a warm-up, then teacher and student act in alternating
blocks of env steps; every visited state is labelled with the teacher's deterministic action;
the aggregated replay buffer trains the student by MSE. The student sees only the
proprioceptive history ('student' observation), never privileged state or the stage.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from randomization.config import RandomizationConfig
from s2r.env import EnvConfig, StageEnv
from student.modules import GRUStudent, MLPStudent
from teacher.checkpoint import atomic_write_bytes, build_actor, load_checkpoint, save_checkpoint
from teacher.runner import CsvLog, EpisodeLog, TbLog, progress_bar


@dataclass
class DistillConfig:
    """Released values (SPEC §5) are the defaults unless noted."""

    arch: str = "mlp"  # 'mlp' (the paper's) | 'gru'
    warmup_steps: int = int(1e7)  # teacher only
    block_steps: int = int(1e5)  # alternation interval, env steps
    buffer_size: int = int(1e6)
    update_every: int = int(1e5)  # env steps between updates
    iterations: int = 100
    batch_size: int = 10_000
    lr: float = 1e-3
    hidden: tuple[int, ...] = (512, 256, 128)
    gru_hidden: int = 128
    seq_len: int = 32  # GRU training chunk length

    def to_dict(self) -> dict:
        return asdict(self)


class ReplayBuffer:
    """FIFO of (student obs, teacher label) chunks of shape (T, N, .): aggregated DAgger data."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, T: int, N: int):
        self.nchunks = max(1, capacity // (T * N))
        self.obs = torch.zeros(self.nchunks, T, N, obs_dim)
        self.label = torch.zeros(self.nchunks, T, N, act_dim)
        self.start = torch.zeros(self.nchunks, T, N, dtype=torch.bool)
        self.ptr, self.full = 0, False

    def add(self, obs: torch.Tensor, label: torch.Tensor, start: torch.Tensor) -> None:
        self.obs[self.ptr], self.label[self.ptr], self.start[self.ptr] = obs, label, start
        self.ptr = (self.ptr + 1) % self.nchunks
        self.full = self.full or self.ptr == 0

    def __len__(self) -> int:
        return self.nchunks if self.full else self.ptr

    def sample_flat(self, batch: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        n = len(self)
        o = self.obs[:n].reshape(-1, self.obs.shape[-1])
        lab = self.label[:n].reshape(-1, self.label.shape[-1])
        idx = torch.randint(0, o.shape[0], (batch,), generator=g)
        return o[idx], lab[idx]

    def sample_seq(self, batch_envs: int, g: torch.Generator):
        c = int(torch.randint(0, len(self), (1,), generator=g))
        envs = torch.randint(0, self.obs.shape[2], (batch_envs,), generator=g)
        return self.obs[c][:, envs], self.label[c][:, envs], self.start[c][:, envs]


def distill(
    teacher_path: str | os.PathLike,
    out: str | os.PathLike,
    total_steps: int,
    num_envs: int,
    dcfg: DistillConfig,
    rand: RandomizationConfig,
    seed: int = 0,
    resume: bool = False,
    checkpoint_every_s: float = 120.0,
    torch_threads: int = 2,
    progress: bool = True,
    nthread: int = 2,
) -> dict:
    """Distill the teacher at teacher_path into a student written to out/checkpoint.pt."""
    torch.set_num_threads(torch_threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = None
    if resume:
        state = load_checkpoint(out / "checkpoint.pt", kind="student")
        dcfg = DistillConfig(
            **{**state["distill_cfg"], "hidden": tuple(state["distill_cfg"]["hidden"])}
        )
        rand = RandomizationConfig.from_dict(state["randomization"])
        teacher_path = state["teacher_path"]
        seed = state["seed"]
    tck = load_checkpoint(teacher_path, kind="teacher")
    teacher = build_actor(tck)
    ecfg = EnvConfig.for_rollouts(tck["env"], num_envs=num_envs, seed=seed, nthread=nthread)
    env = StageEnv(ecfg, rand)
    if dcfg.arch == "gru":
        student: torch.nn.Module = GRUStudent(
            env.student_obs_dim, env.J, env.frame_dim, dcfg.gru_hidden
        )
        hidden = (dcfg.gru_hidden, 128, 64)
    elif dcfg.arch == "mlp":
        student = MLPStudent(env.student_obs_dim, env.J, dcfg.hidden, env.frame_dim)
        hidden = dcfg.hidden
    else:
        raise ValueError(f"unknown student arch {dcfg.arch!r}; use mlp or gru")
    opt = torch.optim.Adam(student.parameters(), lr=dcfg.lr)
    g = torch.Generator().manual_seed(seed)
    step, updates = 0, 0
    if state is not None:
        student.load_state_dict(state["actor"])
        opt.load_state_dict(state["optim"])
        step, updates = state["step"], state["update"]
        torch.set_rng_state(state["torch_rng"])
        g.set_state(state["gen_rng"])
        env.rng.bit_generator.state = state["env_rng"]
    T = 24 if dcfg.arch == "mlp" else dcfg.seq_len
    N = env.n
    buf = ReplayBuffer(dcfg.buffer_size, env.student_obs_dim, env.J, T, N)
    meta = {
        "teacher": str(teacher_path),
        "task": env.task.name,
        "distill_cfg": dcfg.to_dict(),
        "randomization": rand.to_dict(),
        "obs_layout": env.obs_layout("student"),
        "num_envs": N,
        "seed": seed,
    }
    atomic_write_bytes(out / "config.json", json.dumps(meta, indent=1).encode())
    log = CsvLog(out / "distill.csv", step if state is not None else None)
    tb = TbLog(out / "tb", step if state is not None else None)
    eplog = EpisodeLog(len(env.task.stages), env.task.num_costs)
    h = student.initial_state(N) if dcfg.arch == "gru" else None
    obs = env.reset_all()
    start = torch.ones(N, dtype=torch.bool)
    since_update = 0
    t_start = time.time()
    last_ckpt = time.time()
    bar = progress_bar(total_steps, step, progress)

    def save() -> None:
        save_checkpoint(
            out / "checkpoint.pt",
            {
                "kind": "student",
                "arch": dcfg.arch,
                "task": env.task.name,
                "robot": env.task.robot,
                "obs_kind": "student",
                "obs_dim": env.student_obs_dim,
                "act_dim": env.J,
                "hidden": list(hidden),
                "frame_dim": env.frame_dim,
                "actor": student.state_dict(),
                "env": asdict(ecfg),
                "randomization": rand.to_dict(),
                "distill_cfg": dcfg.to_dict(),
                "optim": opt.state_dict(),
                "step": step,
                "update": updates,
                "torch_rng": torch.get_rng_state(),
                "gen_rng": g.get_state(),
                "env_rng": env.rng.bit_generator.state,
                "teacher_path": str(teacher_path),
                "teacher_step": int(tck.get("step", 0)),
                "seed": seed,
                "obs_layout": env.obs_layout("student"),
            },
        )

    try:
        while step < total_steps:
            cobs = torch.zeros(T, N, env.student_obs_dim)
            clab = torch.zeros(T, N, env.J)
            cstart = torch.zeros(T, N, dtype=torch.bool)
            teacher_acts = 0
            for t in range(T):
                so = torch.from_numpy(obs["student"])
                with torch.no_grad():
                    label = teacher(torch.from_numpy(obs["teacher"]))
                    if dcfg.arch == "gru":
                        h = h * (~start).float().view(1, -1, 1)
                        s_act, h = student(so, h)
                    else:
                        s_act = student(so)
                # the schedule: warm-up, then alternating blocks of teacher and student
                block = (step - dcfg.warmup_steps) // dcfg.block_steps
                use_teacher = step < dcfg.warmup_steps or block % 2 == 0
                act = label if use_teacher else s_act
                teacher_acts += int(use_teacher)
                cobs[t], clab[t], cstart[t] = so, label, start
                obs, _, _, done, info = env.step(act.numpy())
                if "episodes" in info:
                    eplog.add(info["episodes"])
                start = torch.from_numpy(done)
                step += N
                since_update += N
            student.normalizer.update(cobs.reshape(-1, env.student_obs_dim))
            buf.add(cobs, clab, cstart)
            row = {"step": step, "teacher_frac": teacher_acts / T}
            if since_update >= dcfg.update_every:
                since_update = 0
                loss = 0.0
                for _ in range(dcfg.iterations):
                    if dcfg.arch == "gru":
                        o, lab, st = buf.sample_seq(max(1, dcfg.batch_size // T), g)
                        h0 = student.initial_state(o.shape[1])
                        pred = student.sequence(o, h0, st)
                    else:
                        o, lab = buf.sample_flat(dcfg.batch_size, g)
                        pred = student(o)
                    mse = ((pred - lab) ** 2).mean()
                    opt.zero_grad()
                    mse.backward()
                    opt.step()
                    loss += float(mse.detach())
                updates += 1
                row["mse"] = loss / dcfg.iterations
                row["update"] = updates
            summ = eplog.summary()
            if summ is not None:
                row.update(summ)
                eplog.clear()
            row["wall_s"] = round(time.time() - t_start, 2)
            log.write(row)
            tb.write(row, step)
            bar.update(N * T)
            post = {"teacher": f"{row['teacher_frac']:.0%}"}
            if "mse" in row:
                post["mse"] = f"{row['mse']:.4f}"
            if summ is not None:
                post["succ"] = f"{summ['success_rate']:.2f}"
            bar.set_postfix(post)
            if time.time() - last_ckpt > checkpoint_every_s:
                save()
                last_ckpt = time.time()
    finally:
        bar.close()
        log.close()
        tb.close()
    save()
    return {"step": step, "updates": updates, "wall_s": time.time() - t_start}
