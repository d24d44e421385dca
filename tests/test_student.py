"""Students: no privileged input, the alternating DAgger schedule, imitation, resume."""

from __future__ import annotations

import csv
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from hardware.observation import FRAME_PARTS
from randomization.config import preset_off
from s2r.env import EnvConfig, StageEnv
from student.distill import DistillConfig, distill
from teacher.checkpoint import load_checkpoint, save_checkpoint
from teacher.modules import MLPActor

PRIVILEGED = (
    "lin_vel",
    "ang_vel",
    "height",
    "foot_contact",
    "friction",
    "restitution",
    "stage_onehot",
)


def _part(name: str) -> str:
    return name.split("[", 1)[0]


def test_student_observation_is_only_what_the_robot_measures():
    env = StageEnv(EnvConfig(num_envs=2, nthread=1), preset_off())
    parts = {_part(n) for n, _ in env.obs_layout("student")}
    assert parts == set(FRAME_PARTS)  # exactly the hardware layer's signals
    assert not parts & set(PRIVILEGED)
    teacher_parts = {_part(n) for n, _ in env.obs_layout("teacher")}
    assert set(PRIVILEGED) <= teacher_parts  # the teacher does see them
    assert env.student_obs_dim == sum(s for _, s in env.obs_layout("student"))


def test_privileged_state_does_not_leak_into_the_student_observation():
    """Same proprioception, different friction/restitution/velocity: same student input."""
    env = StageEnv(EnvConfig(num_envs=2, nthread=1), preset_off())
    env.params["friction"][:] = (0.2, 2.5)
    env.params["restitution"][:] = (0.0, 0.3)
    env.engine.qvel[1, 0:3] = (0.7, -0.3, 0.1)  # base linear velocity differs
    env.engine.qpos[1, 0:2] += (3.0, -2.0)  # and the position on the floor
    obs = env.observe()
    assert np.array_equal(obs["student"][0], obs["student"][1])
    assert not np.array_equal(obs["teacher"][0], obs["teacher"][1])


def _teacher_ckpt(path: Path) -> Path:
    env = StageEnv(EnvConfig(num_envs=1, nthread=1), preset_off())
    torch.manual_seed(0)
    net = MLPActor(env.teacher_obs_dim, env.J, (32, 32))
    with torch.no_grad():
        net.net[-1].weight.normal_(0, 0.05)
    ecfg = asdict(EnvConfig(nthread=1))
    save_checkpoint(
        path,
        {
            "kind": "teacher",
            "arch": "mlp",
            "task": "go1-backflip",
            "obs_dim": env.teacher_obs_dim,
            "act_dim": env.J,
            "hidden": [32, 32],
            "frame_dim": env.frame_dim,
            "actor": net.state_dict(),
            "env": ecfg,
            "step": 0,
        },
    )
    return path


@pytest.mark.parametrize("arch", ["mlp", "gru"])
def test_distill_schedule_imitation_and_resume(tmp_path: Path, arch: str):
    teacher = _teacher_ckpt(tmp_path / "teacher.pt")
    out = tmp_path / f"student-{arch}"
    n = 16
    T = 24 if arch == "mlp" else 8
    block = n * T  # one chunk per block
    dcfg = DistillConfig(
        arch=arch,
        warmup_steps=2 * block,
        block_steps=block,
        update_every=block,
        iterations=15,
        batch_size=256,
        seq_len=T,
        hidden=(64, 64),
        gru_hidden=32,
    )
    distill(
        teacher,
        out,
        6 * block,
        n,
        dcfg,
        preset_off(),
        seed=3,
        progress=False,
        torch_threads=1,
        nthread=1,
    )
    with open(out / "distill.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    frac = [float(r["teacher_frac"]) for r in rows]
    # warm-up (teacher only), then alternating blocks: teacher, student, teacher, student
    assert frac == [1.0, 1.0, 1.0, 0.0, 1.0, 0.0]
    mse = [float(r["mse"]) for r in rows]
    assert mse[-1] < mse[0]  # the student learns the teacher's labels
    ck = load_checkpoint(out, kind="student")
    assert ck["arch"] == arch and ck["step"] == 6 * block
    assert ck["obs_dim"] == 420
    # resume: continues the step counter and the log
    distill(
        None,
        out,
        8 * block,
        n,
        dcfg,
        preset_off(),
        resume=True,
        progress=False,
        torch_threads=1,
        nthread=1,
    )
    with open(out / "distill.csv", newline="") as f:
        steps = [int(r["step"]) for r in csv.DictReader(f)]
    assert steps == [block * (k + 1) for k in range(8)]
    # TensorBoard event files beside the CSV (two writers: the run and its resume)
    assert len(list((out / "tb").glob("events.out.tfevents.*"))) == 2
