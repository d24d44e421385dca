"""Helpers of the hardware tests: a tiny exported policy (onnx.helper) and Python policies."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from hardware.observation import expected_layouts
from s2r.contract import PolicyContract
from s2r.robots import GO1

BACKFLIP_STAGES = ["stand", "sit", "jump", "air", "land"]
COMMITTED_STUDENT = Path(__file__).resolve().parents[1] / "exported" / "go1-backflip-student.onnx"


def deploy_policy(tmp_path) -> str:
    """The committed student once it exists, else a small test policy."""
    if COMMITTED_STUDENT.is_file():
        return str(COMMITTED_STUDENT)
    return write_test_policy(tmp_path / "p.onnx", scale=0.3)


def go1_contract(history: int = 10, task: str = "go1-backflip") -> PolicyContract:
    frame, obs = expected_layouts(12, history)
    return PolicyContract(
        robot="go1",
        task=task,
        kind="student",
        arch="mlp",
        obs_dim=sum(s for _, s in obs),
        action_dim=12,
        obs_layout=obs,
        frame_layout=frame,
        history=history,
        joint_names=list(GO1.joint_names),
        default_q=list(GO1.default_q),
        kp=list(GO1.kp),
        kd=list(GO1.kd),
        action_scale=0.25,
        ema=0.5,
        control_dt=0.02,
        physics_dt=0.005,
        action_lag_steps=6,
        command="trigger",
        stages=BACKFLIP_STAGES,
    )


def write_test_policy(path, scale: float = 0.0, seed: int = 0) -> str:
    """obs (B, 420) -> action (B, 12): tanh(obs W) with W ~ scale * N(0, 1/420) (0: stand)."""
    c = go1_contract()
    w = np.random.default_rng(seed).normal(0, 1, (c.obs_dim, 12)) * scale / np.sqrt(c.obs_dim)
    graph = helper.make_graph(
        [
            helper.make_node("MatMul", ["obs", "W"], ["z"]),
            helper.make_node("Tanh", ["z"], ["action"]),
        ],
        "test_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", c.obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 12])],
        [numpy_helper.from_array(w.astype(np.float32), "W")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in c.to_metadata().items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
    return str(path)


class PyPolicy:
    """A policy in Python: zeros, or NaN from step `nan_at`, or `sleep_s` from step `slow_at`."""

    def __init__(self, nan_at: int | None = None, slow_at: int | None = None, sleep_s: float = 0.2):
        self.contract = go1_contract()
        self.nan_at, self.slow_at, self.sleep_s = nan_at, slow_at, sleep_s
        self.steps = 0
        self.obs: list[np.ndarray] = []
        self.t_nan = self.t_slow = None

    def reset(self) -> None:
        self.steps = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.obs.append(obs.copy())
        self.steps += 1
        if self.slow_at is not None and self.steps > self.slow_at:
            self.t_slow = self.t_slow or time.perf_counter()
            time.sleep(self.sleep_s)
        if self.nan_at is not None and self.steps > self.nan_at:
            self.t_nan = self.t_nan or time.perf_counter()
            return np.full(12, np.nan, dtype=np.float32)
        return np.zeros(12, dtype=np.float32)
