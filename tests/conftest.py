"""Shared test setup: offline Menagerie models, one BLAS thread, small env factories."""

from __future__ import annotations

import os
from pathlib import Path

# the repo's sibling shared/menagerie (never download in tests); set before mujoco imports
_MENAGERIE = Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
os.environ.setdefault("MENAGERIE_ROOT", str(_MENAGERIE))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def menagerie_root() -> Path:
    """The folder MENAGERIE_ROOT points at (tests never download models)."""
    root = Path(os.environ["MENAGERIE_ROOT"])
    if not (root / "unitree_go1" / "scene.xml").is_file():
        pytest.skip(f"no Menagerie models at {root}")
    return root


@pytest.fixture
def make_env(menagerie_root):
    """Factory of small StageEnvs: make_env(task=..., num_envs=..., rand=..., **EnvConfig)."""
    from randomization.config import preset_off
    from s2r.env import EnvConfig, StageEnv

    def make(task: str = "go1-backflip", num_envs: int = 4, rand=None, **kw):
        kw.setdefault("nthread", 1)
        cfg = EnvConfig(task=task, num_envs=num_envs, **kw)
        return StageEnv(cfg, preset_off() if rand is None else rand)

    return make


def zeros(env) -> np.ndarray:
    """A zero action for every env."""
    return np.zeros((env.n, env.J))


def rot_y(angle: float) -> np.ndarray:
    """Rotation about world y by `angle` (body to world)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_x(angle: float) -> np.ndarray:
    """Rotation about world x by `angle` (body to world)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def quat_of(rot: np.ndarray) -> np.ndarray:
    """wxyz quaternion of a rotation matrix."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rot, dtype=np.float64).ravel())
    return q


@pytest.fixture
def make_state():
    """Factory of hand-built SimStates: make_state(task, n=1, **field overrides).

    Defaults: upright, standing at 0.35 m, at rest, every foot down, no link contact,
    default joint pose, t = 0, stage 0. `rot` may be one (3,3) matrix for every env.
    """
    from s2r.robots import get_robot
    from s2r.tasks.base import SimState

    def make(task, n: int = 1, **kw) -> SimState:
        robot = get_robot(task.robot)
        r = robot.arrays()
        J, F = robot.num_joints, len(robot.feet)
        groups = list(robot.body_links)
        rot = np.asarray(kw.pop("rot", np.eye(3)), dtype=np.float64)
        if rot.ndim == 2:
            rot = np.broadcast_to(rot, (n, 3, 3)).copy()
        base = dict(
            height=np.full(n, 0.35),
            rot=rot,
            lin_vel=np.zeros((n, 3)),
            ang_vel=np.zeros((n, 3)),
            q=np.tile(r["default_q"], (n, 1)),
            qd=np.zeros((n, J)),
            tau=np.zeros((n, J)),
            foot_contact=np.ones((n, F), dtype=bool),
            foot_force=np.full((n, F), 30.0),
            link_contact={g: np.zeros(n, dtype=bool) for g in groups},
            link_each={g: np.zeros((n, len(robot.body_links[g])), dtype=bool) for g in groups},
            t=np.zeros(n),
            stage=np.zeros(n, dtype=np.int64),
            stage_time=np.zeros(n),
            start_time=np.zeros(n),
            turn=np.zeros(n),
            command=np.zeros((n, 3)),
            robot=robot,
            q_default=r["default_q"],
            q_min=r["q_min"],
            q_max=r["q_max"],
            half_turned=np.zeros(n, dtype=bool),
        )
        for key, value in kw.items():
            if key not in base:
                raise KeyError(key)
            if isinstance(base[key], dict):
                base[key].update(
                    {g: np.broadcast_to(v, base[key][g].shape).copy() for g, v in value.items()}
                )
            elif key in ("robot", "q_default", "q_min", "q_max"):
                base[key] = value
            else:
                base[key] = np.broadcast_to(value, np.shape(base[key])).copy()
        return SimState(**base)

    return make
