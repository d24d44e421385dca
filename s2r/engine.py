"""The physics engine seam: N simulations of one model behind a small interface.

`CpuMujocoEngine` wraps `mujoco.batch.Batch` (multi-threaded C MuJoCo, GIL released). A GPU
engine (MuJoCo Warp) would implement the same five members; nothing above this file touches
MuJoCo's batch API.
"""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np


class EngineError(RuntimeError):
    """A simulation became unstable (NaN, divergence) or the engine failed."""


class CpuMujocoEngine:
    """N environments of one MjModel on CPU MuJoCo threads."""

    def __init__(self, model: mujoco.MjModel, nenv: int, nthread: int = 2):
        self.model = model
        self.nenv = nenv
        self.batch = mujoco.batch.Batch(model, nenv, nthread)
        # state views (writes are the next step's state)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        # derived outputs, refreshed after each call
        self.sensordata = self.batch.bind("sensordata")
        self.actuator_force = self.batch.bind("actuator_force")
        self._kin: mujoco.batch.Batch | None = None  # for geom_poses, made on first use
        self._warn_seen = self._bad_state_warnings()

    def _bad_state_warnings(self) -> np.ndarray:
        # mjWARN_BADQPOS, BADQVEL, BADQACC counters per simulation
        return self.batch.warning[:, 3:6, 1].copy()

    def diverged(self) -> np.ndarray:
        """(nenv,) bool: envs whose state MuJoCo found unstable and reset since the last call."""
        now = self._bad_state_warnings()
        out = (now != self._warn_seen).any(axis=1)
        self._warn_seen = now
        return out

    def step(self, nstep: int, ids: np.ndarray | None = None) -> None:
        """Advance the (selected) environments by nstep physics steps."""
        try:
            self.batch.step(ids, nstep)
        except mujoco.batch.SimulationError as e:
            raise EngineError(str(e)) from e

    def reset(
        self,
        ids: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray,
        ctrl: np.ndarray | None = None,
    ) -> None:
        """Reset the given environments to (qpos, qvel[, ctrl]), clearing warm-starts, then
        forward (so contact sensors and actuator forces describe the new state)."""
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        if ctrl is not None:
            self.ctrl[ids] = ctrl
        self.batch.forward(ids)

    def geom_poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (k, ngeom, 3) and rotations (k, ngeom, 3, 3) of every geom at the
        given (k, nq) configurations; the simulations themselves are untouched."""
        k = len(qpos)
        if self._kin is None or self._kin.nsim < k:
            self._kin = mujoco.batch.Batch(self.model, max(k, self.nenv), 1)
            self._kin_views = tuple(self._kin.bind(f) for f in ("qpos", "geom_xpos", "geom_xmat"))
        q, xpos, xmat = self._kin_views
        ids = np.arange(k)
        q[ids] = qpos
        self._kin.forward(ids, stage=mujoco.mjtStage.mjSTAGE_POS.value)
        return xpos[ids].copy(), xmat[ids].reshape(k, -1, 3, 3).copy()

    def per_env(self, field: str) -> np.ndarray:
        """A live (nenv, ...) array of a model field that may differ per environment."""
        return self.batch.expand(field)

    def set_const(self, ids: np.ndarray | None = None) -> None:
        """Recompute derived model constants after writing per-env masses or inertias."""
        self.batch.set_const(ids)

    def get_model(self, env: int) -> mujoco.MjModel:
        return self.batch.get_model(env)

    def get_data(self, env: int) -> mujoco.MjData:
        return self.batch.get_data(env)


def make_engine(kind: str, model: mujoco.MjModel, nenv: int, nthread: int = 2):
    """The engine by name; 'cpu' is C MuJoCo (the only one on a machine without a GPU)."""
    if kind == "cpu":
        return CpuMujocoEngine(model, nenv, nthread)
    raise ValueError(f"unknown engine {kind!r}; available: cpu")
