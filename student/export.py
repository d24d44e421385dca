"""Export a checkpoint's actor (teacher or student, MLP or GRU) to a self-describing ONNX file.

The graph holds the observation normalizer (its mean/std are constants of the graph), takes a
dynamic batch, and a recurrent actor's state is explicit: 'obs' [, 'h_in'] -> 'action'
[, 'h_out']. The PolicyContract goes into metadata_props. The file is written to a temp
name, checked with onnxruntime against torch through the deploy wrapper, and renamed only if
the largest error, |onnx - torch| / (1 + |torch|) (absolute for small actions, relative for
large ones: float32 rounding grows with the action), is within tolerance.

Exporter: `torch.onnx.export(..., dynamo=False)` (TorchScript tracing) at opset 17. Checked
on torch 2.13: the dynamo exporter also reproduces these networks, but it only emits opset
>= 18 and reaches 17 through the onnx version converter, it turns a batch-1 example into a
static batch of 1 (the GRU graph then refuses any other batch), and it takes ~4 s per
network against ~0.1 s. Tracing is exact for these static graphs (no data-dependent control
flow); its deprecation warning is silenced here and the verification below guards against
any regression. Opset 17 runs on onnxruntime >= 1.13, older than most robot computers ship.
"""

from __future__ import annotations

import io
import os
import time
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from s2r import __version__
from s2r.contract import ContractError, PolicyContract

OPSET = 17
TOLERANCE = 1e-5
ROLLOUT_STEPS = 64
EXPORTER = f"torch.onnx.export(dynamo=False) torch {torch.__version__} opset {OPSET}"


class ExportError(RuntimeError):
    """An export that could not be made or did not reproduce the torch policy."""


@dataclass
class ExportResult:
    path: str
    contract: PolicyContract
    errors: dict[str, float] = field(default_factory=dict)  # max |onnx - torch| per check
    seconds: float = 0.0

    @property
    def max_error(self) -> float:
        return max(self.errors.values())


class _Recurrent(nn.Module):
    """(obs, h_in) -> (action, h_out) for tracing a GRU actor with named state."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(obs, h)


def _env_config(ckpt: dict):
    from s2r.env import EnvConfig

    known = {f.name for f in fields(EnvConfig)}
    env = {k: v for k, v in dict(ckpt.get("env") or {}).items() if k in known}
    env.update(task=ckpt["task"], num_envs=1, nthread=1, engine="cpu")
    return EnvConfig.from_saved(env)


def _action_lag(ckpt: dict) -> int:
    """Physics steps of action delay the policy was trained with (the range's midpoint)."""
    from randomization.config import RandomizationConfig

    lag = (ckpt.get("randomization") or {}).get("action_lag")
    if lag is None:
        d = RandomizationConfig().action_lag
        lag = {"lo": d.lo, "hi": d.hi, "enabled": d.enabled}
    if not lag.get("enabled", True):
        return 0
    return int(round((float(lag["lo"]) + float(lag["hi"])) / 2))


def build_contract(ckpt: dict, sha256: str = "") -> PolicyContract:
    """The contract of a checkpoint's policy: layouts and timing from its env config."""
    from randomization.config import preset_off
    from s2r.env import StageEnv, frame_names

    kind, arch = ckpt["kind"], ckpt["arch"]
    if kind not in ("teacher", "student") or arch not in ("mlp", "gru"):
        raise ExportError(f"unknown policy kind/arch {kind!r}/{arch!r}")
    env = StageEnv(_env_config(ckpt), preset_off())  # one env: layouts, dt; no stepping
    robot, task, cfg = env.robot, env.task, env.cfg
    layout = env.obs_layout(kind)
    if sum(s for _, s in layout) != ckpt["obs_dim"]:
        raise ExportError(
            f"checkpoint obs_dim {ckpt['obs_dim']} but the {kind} observation of {task.name} "
            f"with its env config has {sum(s for _, s in layout)}"
        )
    if ckpt["act_dim"] != robot.num_joints:
        raise ExportError(
            f"checkpoint act_dim {ckpt['act_dim']}, {robot.name} has {robot.num_joints}"
        )
    hidden = tuple(ckpt.get("hidden", ()))
    if arch == "gru" and ckpt.get("frame_dim") != env.frame_dim:
        raise ExportError(
            f"GRU frame_dim {ckpt.get('frame_dim')}, the env frame has {env.frame_dim}"
        )
    return PolicyContract(
        robot=robot.name,
        task=task.name,
        kind=kind,
        arch=arch,
        obs_dim=int(ckpt["obs_dim"]),
        action_dim=int(ckpt["act_dim"]),
        obs_layout=layout,
        frame_layout=frame_names(robot.num_joints),
        history=cfg.teacher_history if kind == "teacher" else cfg.student_history,
        joint_names=list(robot.joint_names),
        default_q=list(robot.default_q),
        kp=list(robot.kp),
        kd=list(robot.kd),
        action_scale=float(robot.action_scale),
        ema=float(cfg.ema),
        control_dt=float(env.dt),
        physics_dt=float(env.dt_phys),
        action_lag_steps=_action_lag(ckpt),
        command=task.command,
        stages=list(task.stages),
        recurrent_state=[1, 1, int(hidden[0])] if arch == "gru" else [],
        s2r_version=__version__,
        checkpoint_sha256=sha256,
    )


def to_onnx(net: nn.Module, contract: PolicyContract) -> onnx.ModelProto:
    """Trace the actor (normalizer included) into an ONNX model with the contract attached."""
    obs = torch.zeros(1, net.obs_dim)
    if contract.recurrent_state:
        module, args = _Recurrent(net), (obs, torch.zeros(*contract.recurrent_state))
        names = (["obs", "h_in"], ["action", "h_out"])
        axes = {"obs": {0: "batch"}, "h_in": {1: "batch"}, "action": {0: "batch"}}
        axes["h_out"] = {1: "batch"}
    else:
        module, args = net, (obs,)
        names = (["obs"], ["action"])
        axes = {"obs": {0: "batch"}, "action": {0: "batch"}}
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter's notice
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # nn.GRU's shape asserts
        warnings.filterwarnings("ignore", message=".*batch_size other than 1.*GRU")
        torch.onnx.export(
            module.eval(),
            args,
            buf,
            input_names=names[0],
            output_names=names[1],
            dynamic_axes=axes,
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
    model = onnx.load_model_from_string(buf.getvalue())
    model.producer_name, model.producer_version = "s2r", __version__
    model.doc_string = (
        f"s2r {contract.kind} {contract.arch} policy for {contract.robot} {contract.task}"
    )
    meta = {**contract.to_metadata(), "s2r.exporter": EXPORTER}
    del model.metadata_props[:]
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(model)
    return model


def _test_obs(net: nn.Module, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Random non-zero observations around the normalizer's mean, some far enough to clip."""
    mean = net.normalizer.mean.numpy().astype(np.float64)
    std = np.sqrt(net.normalizer.var.numpy().astype(np.float64) + net.normalizer.eps)
    z = rng.standard_normal(shape)
    scale = rng.choice([0.3, 1.0, 3.0, 30.0], size=shape[:-1] + (1,))
    x = mean + std * z * scale
    x[x == 0] = 1e-3
    return x.astype(np.float32)


def _scaled_error(got: np.ndarray, want: np.ndarray) -> float:
    """max |got - want| / (1 + |want|); NaN anywhere gives NaN."""
    d = np.abs(got.astype(np.float64) - want) / (1.0 + np.abs(want))
    return float(np.nan if np.isnan(d).any() else d.max())


@torch.no_grad()
def verify(
    path: str, net: nn.Module, seed: int = 0, steps: int = ROLLOUT_STEPS
) -> dict[str, float]:
    """Max |onnxruntime - torch| / (1 + |torch|) through the deploy wrapper: a batch and a
    step-by-step rollout."""
    from hardware.onnx_policy import OnnxPolicy

    policy = OnnxPolicy(path, robot_name=None)
    c = policy.contract
    rng = np.random.default_rng(seed)
    errors = {}
    rec = policy.recurrent
    # batch of 256 (dynamic batch); for a GRU 8 steps of it, each side feeding its own state
    xb = _test_obs(net, (8 if rec else 1, 256, c.obs_dim), rng)
    h = torch.zeros(1, 256, c.recurrent_state[-1]) if rec else None
    err = 0.0
    for x in xb:
        ref, h = net(torch.from_numpy(x), h) if rec else (net(torch.from_numpy(x)), None)
        err = max(err, _scaled_error(policy.act_batch(x), ref.numpy()))
    errors["batch256"] = err
    # act() step by step (batch 1, the wrapper's own state for a GRU)
    xs = _test_obs(net, (steps, c.obs_dim), rng)
    policy.reset()
    h = torch.zeros(*c.recurrent_state) if rec else None
    err = 0.0
    for x in xs:
        t = torch.from_numpy(x)[None]
        ref, h = net(t, h) if rec else (net(t), None)
        err = max(err, _scaled_error(policy.act(x), ref[0].numpy()))
        if rec:
            err = max(err, _scaled_error(policy.recurrent_state, h.numpy()))
    errors[f"rollout{steps}" if rec else f"steps{steps}"] = err
    return errors


def export_onnx(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    tol: float = TOLERANCE,
    seed: int = 0,
) -> ExportResult:
    """Export, verify, and atomically write `out`; on any failure no file is left behind."""
    from teacher.checkpoint import build_actor, file_sha256, load_checkpoint

    t0 = time.perf_counter()
    torch.set_num_threads(1)
    ckpt = load_checkpoint(checkpoint)
    contract = build_contract(ckpt, file_sha256(ckpt["_path"]))
    net = build_actor(ckpt).float().eval()
    model = to_onnx(net, contract)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(model.SerializeToString())
            f.flush()
            os.fsync(f.fileno())
        try:
            errors = verify(str(tmp), net, seed)
        except ContractError as e:
            raise ExportError(f"the exported file does not load on the deploy side: {e}") from None
        worst = max(errors.values())
        if not worst <= tol:  # also catches NaN
            raise ExportError(
                f"onnxruntime differs from torch by {worst:.3g} (max |diff| / (1 + |torch|); "
                + ", ".join(f"{k} {v:.3g}" for k, v in errors.items())
                + f"), above the tolerance {tol:g}; nothing written to {out}"
            )
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return ExportResult(str(out), contract, errors, time.perf_counter() - t0)
