"""Policy latency: one batch-1 inference through the deploy wrapper against torch eager.

Both run on one thread in this process, alternating in rounds so that they see the same
machine load, on the same observations (numpy in, numpy out for both).
"""

from __future__ import annotations

import os
import time

import numpy as np


def _percentiles(ns: list[int]) -> dict[str, float]:
    us = np.asarray(ns, dtype=np.float64) / 1e3
    return {
        "p50_us": round(float(np.percentile(us, 50)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "mean_us": round(float(us.mean()), 2),
    }


def _timed(fn, obs: np.ndarray, n: int, out: list[int]) -> None:
    clock = time.perf_counter_ns
    for i in range(n):
        x = obs[i % len(obs)]
        t = clock()
        fn(x)
        out.append(clock() - t)


def bench_policy(
    onnx_path: str,
    checkpoint: str | None = None,
    iters: int = 10000,
    rounds: int = 20,
    warmup: int = 200,
    seed: int = 0,
) -> dict:
    """p50/p99 latency of `OnnxPolicy.act` and, given the checkpoint, of the torch actor."""
    from hardware.onnx_policy import OnnxPolicy

    policy = OnnxPolicy(onnx_path)
    c = policy.contract
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((64, c.obs_dim)).astype(np.float32)
    res: dict = {
        "onnx": str(onnx_path),
        "robot": c.robot,
        "task": c.task,
        "kind": c.kind,
        "arch": c.arch,
        "obs_dim": c.obs_dim,
        "action_dim": c.action_dim,
        "batch": 1,
        "threads": 1,
        "iters": iters,
    }
    torch_step = None
    if checkpoint is None:
        res["torch_note"] = (
            "torch eager skipped: pass --checkpoint (the ONNX holds no torch module)"
        )
    else:
        torch_step = _torch_step(checkpoint, c)
    sides = {"onnx_wrapper": policy.act, "onnx_plain_run": _plain_run(str(onnx_path), c)}
    if torch_step is not None:
        sides["torch_eager"] = torch_step
    per_round = max(1, iters // rounds)
    times: dict[str, list[int]] = {k: [] for k in sides}
    for fn in sides.values():
        _timed(fn, obs, warmup, [])
    for _ in range(rounds):
        for k, fn in sides.items():
            _timed(fn, obs, per_round, times[k])
    for k, ns in times.items():
        res[k] = _percentiles(ns)
    if torch_step is not None:
        res["speedup_p50"] = round(res["torch_eager"]["p50_us"] / res["onnx_wrapper"]["p50_us"], 2)
        res["speedup_p99"] = round(res["torch_eager"]["p99_us"] / res["onnx_wrapper"]["p99_us"], 2)
    res["goal"] = {"onnx_p99_le_50us": res["onnx_wrapper"]["p99_us"] <= 50.0}
    if torch_step is not None:
        res["goal"]["speedup_p50_ge_3"] = res["speedup_p50"] >= 3.0
    res["loadavg_1min"] = round(os.getloadavg()[0], 2)
    res["cpus"] = os.cpu_count()
    return res


def _plain_run(path: str, contract):
    """A second session on the same file through a plain `run` (dict in, new arrays out)."""
    import onnxruntime as ort

    from hardware.onnx_policy import session_options

    sess = ort.InferenceSession(path, session_options(), providers=["CPUExecutionProvider"])
    h = {"h": None}
    if contract.recurrent_state:
        h["h"] = np.zeros(contract.recurrent_state, np.float32)

        def step(x: np.ndarray) -> np.ndarray:
            a, h["h"] = sess.run(None, {"obs": x[None], "h_in": h["h"]})
            return a[0]

    else:

        def step(x: np.ndarray) -> np.ndarray:
            return sess.run(None, {"obs": x[None]})[0][0]

    return step


def _torch_step(checkpoint: str, contract):
    """The checkpoint's actor as obs (obs_dim,) -> action (A,) numpy, state kept for a GRU."""
    import torch

    from teacher.checkpoint import CheckpointError, build_actor, file_sha256, load_checkpoint

    torch.set_num_threads(1)
    ckpt = load_checkpoint(checkpoint)
    sha = file_sha256(ckpt["_path"])
    if contract.checkpoint_sha256 and sha != contract.checkpoint_sha256:
        raise CheckpointError(
            f"{checkpoint} (sha256 {sha[:12]}...) is not the checkpoint this ONNX was exported "
            f"from ({contract.checkpoint_sha256[:12]}...)"
        )
    net = build_actor(ckpt).float().eval()
    if contract.recurrent_state:
        state = {"h": torch.zeros(*contract.recurrent_state)}

        def step(x: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                a, state["h"] = net(torch.from_numpy(x)[None], state["h"])
                return a[0].numpy()

    else:

        def step(x: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                return net(torch.from_numpy(x)[None])[0].numpy()

    return step
