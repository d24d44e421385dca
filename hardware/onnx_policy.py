"""The deployed policy: an exported ONNX file, its contract read from the file alone.

Imports only numpy, onnx (metadata), onnxruntime and s2r.contract; s2r.robots (numpy and
mujoco) only when a robot name is given. Never torch.

Inputs 'obs' (B, obs_dim) [and 'h_in' (1, B, H)] -> outputs 'action' (B, A) [and 'h_out'].
`act` runs batch 1 through pre-allocated, io-bound buffers (the recurrent state ping-pongs
between two of them); `act_batch` runs any batch through a plain `run`. One caller at a time:
the buffers are shared, so an OnnxPolicy is not for concurrent use from several threads.
"""

from __future__ import annotations

import math
import os

import numpy as np
import onnx
import onnxruntime as ort

from s2r.contract import ContractError, PolicyContract

OBS, H_IN, ACTION, H_OUT = "obs", "h_in", "action", "h_out"


class PolicyFileError(ContractError):
    """A policy file that cannot be read: missing, truncated, or not an ONNX model."""


def session_options() -> ort.SessionOptions:
    """One thread, sequential execution, full graph optimization."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return so


def load_model(path: str | os.PathLike) -> tuple[bytes, onnx.ModelProto]:
    """The file's bytes and parsed model; PolicyFileError if missing, truncated or not ONNX."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise PolicyFileError(f"cannot read policy {path}: {e.strerror or e}") from None
    try:
        model = onnx.load_model_from_string(data)
    except Exception as e:  # protobuf DecodeError on a truncated or foreign file
        raise PolicyFileError(
            f"{path} is not a readable ONNX model (truncated or corrupt? "
            f"{type(e).__name__}: {str(e)[:120]})"
        ) from None
    if not model.HasField("graph") or not model.graph.node or not model.opset_import:
        raise PolicyFileError(f"{path} holds no ONNX graph (empty, truncated or not ONNX)")
    return data, model


def read_contract(model: onnx.ModelProto, path: str | os.PathLike = "policy") -> PolicyContract:
    """The PolicyContract in the model's metadata_props; ContractError if missing or bad."""
    meta = {p.key: p.value for p in model.metadata_props}
    if not any(k.startswith("s2r.") for k in meta):
        raise ContractError(f"{path} carries no s2r metadata: not exported by `s2r export onnx`")
    try:
        return PolicyContract.from_metadata(meta)
    except ContractError as e:
        raise ContractError(f"{path}: {e}") from None
    except (TypeError, ValueError, AttributeError) as e:
        raise ContractError(f"{path}: malformed policy metadata ({e})") from None


def _dims(vi: onnx.ValueInfoProto) -> list[int | str]:
    return [
        d.dim_value if d.HasField("dim_value") else d.dim_param
        for d in vi.type.tensor_type.shape.dim
    ]


def check_graph(model: onnx.ModelProto, c: PolicyContract, path: str | os.PathLike) -> None:
    """Refuse a graph whose inputs/outputs disagree with its contract."""
    inits = {i.name for i in model.graph.initializer}
    ins = {i.name: i for i in model.graph.input if i.name not in inits}
    outs = {o.name: o for o in model.graph.output}
    rec = bool(c.recurrent_state)
    want_in, want_out = [OBS, H_IN] if rec else [OBS], [ACTION, H_OUT] if rec else [ACTION]
    if sorted(ins) != sorted(want_in) or sorted(outs) != sorted(want_out):
        raise ContractError(
            f"{path}: graph inputs {sorted(ins)} -> outputs {sorted(outs)}, but a {c.arch} "
            f"policy has {want_in} -> {want_out}"
        )
    for name, vi in (*ins.items(), *outs.items()):
        if vi.type.tensor_type.elem_type != onnx.TensorProto.FLOAT:
            raise ContractError(f"{path}: graph {name!r} is not float32")
    checks = [(OBS, 2, -1, c.obs_dim, "observation size (obs_dim)")]
    checks.append((ACTION, 2, -1, c.action_dim, "action size (action_dim)"))
    if rec:
        h = int(c.recurrent_state[-1])
        checks += [(H_IN, 3, -1, h, "recurrent state size"), (H_OUT, 3, -1, h, "state size")]
    for name, rank, axis, want, what in checks:
        d = _dims(ins.get(name) or outs[name])
        if len(d) != rank:
            raise ContractError(f"{path}: graph {name!r} has rank {len(d)}, expected {rank}")
        if isinstance(d[axis], int) and d[axis] != want:
            raise ContractError(
                f"{path}: graph {name!r} has {d[axis]} features but the contract's {what} is "
                f"{want} (shape {d})"
            )


class OnnxPolicy:
    """An exported policy on onnxruntime (1 thread), checked against its contract and robot."""

    def __init__(self, path: str, robot_name: str | None = None):
        self.path = str(path)
        data, model = load_model(path)
        self.contract = c = read_contract(model, path)
        check_graph(model, c, path)
        if robot_name is not None:
            from s2r.robots import get_robot  # numpy + mujoco, no torch

            robot = get_robot(robot_name)
            c.check_robot(robot.name, robot.joint_names)
        try:
            self._sess = ort.InferenceSession(
                data, session_options(), providers=["CPUExecutionProvider"]
            )
        except Exception as e:
            raise PolicyFileError(f"onnxruntime cannot load {path}: {str(e)[:200]}") from None
        self.obs_dim, self.action_dim = c.obs_dim, c.action_dim
        self.recurrent = bool(c.recurrent_state)
        self._out_names = [ACTION, H_OUT] if self.recurrent else [ACTION]
        self._obs = np.zeros((1, self.obs_dim), np.float32)
        self._act = np.zeros((1, self.action_dim), np.float32)
        hshape = (1, 1, int(c.recurrent_state[-1])) if self.recurrent else (0,)
        self._h = [np.zeros(hshape, np.float32), np.zeros(hshape, np.float32)]
        self._hb: np.ndarray | None = None
        self._cur, self._flip = 0, int(self.recurrent)
        self._obs_shape, self._obs1, self._act1 = (self.obs_dim,), self._obs[0], self._act[0]
        self._zeros = np.zeros(self.obs_dim, np.float32)
        self._bind()
        self._dry_run()
        self.reset()

    # ---------------------------------------------------------------- set-up
    def _bind(self) -> None:
        """Two io-bindings (h ping-pong) over the pre-allocated batch-1 buffers."""
        self._bindings = []
        for k in (0, 1) if self.recurrent else (0,):
            b = self._sess.io_binding()
            b.bind_cpu_input(OBS, self._obs)
            b.bind_output(
                ACTION, "cpu", 0, np.float32, list(self._act.shape), self._act.ctypes.data
            )
            if self.recurrent:
                src, dst = self._h[k], self._h[1 - k]
                b.bind_cpu_input(H_IN, src)
                b.bind_output(H_OUT, "cpu", 0, np.float32, list(dst.shape), dst.ctypes.data)
            self._bindings.append(b)
        self._run_opts = ort.RunOptions()
        # the C-level call skips the Python wrapper's per-run graph-capture checks, which cost
        # more than the network here (about 70 us); the public method is the fallback
        c_run = getattr(getattr(self._sess, "_sess", None), "run_with_iobinding", None)
        c_bind = [getattr(b, "_iobinding", None) for b in self._bindings]
        if c_run is not None and all(x is not None for x in c_bind):
            self._run, self._run_args = c_run, c_bind
        else:  # pragma: no cover - another onnxruntime layout
            self._run, self._run_args = self._sess.run_with_iobinding, self._bindings

    def _dry_run(self) -> None:
        """Run zeros once: output shapes must match the contract (and it warms the session)."""
        feed = {OBS: np.zeros((2, self.obs_dim), np.float32)}
        if self.recurrent:
            feed[H_IN] = np.zeros((1, 2, self._h[0].shape[-1]), np.float32)
        try:
            outs = self._sess.run(self._out_names, feed)
        except Exception as e:
            raise PolicyFileError(f"{self.path}: the graph fails on a batch of 2: {e}") from None
        want = [(2, self.action_dim)] + ([feed[H_IN].shape] if self.recurrent else [])
        for name, o, w in zip(self._out_names, outs, want, strict=True):
            if tuple(o.shape) != tuple(w):
                raise ContractError(
                    f"{self.path}: graph output {name!r} has shape {tuple(o.shape)} for a batch "
                    f"of 2, the contract says {tuple(w)}"
                )

    # ---------------------------------------------------------------- run
    def reset(self) -> None:
        """Zero the recurrent state (of `act` and of `act_batch`)."""
        for h in self._h:
            h.fill(0.0)
        self._cur = 0
        self._hb = None

    @property
    def recurrent_state(self) -> np.ndarray | None:
        """A copy of `act`'s recurrent state (1, 1, H), None for a feed-forward policy."""
        return self._h[self._cur].copy() if self.recurrent else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One control step: obs (obs_dim,) -> action (action_dim,), a fresh array."""
        if obs.__class__ is not np.ndarray:
            obs = np.asarray(obs)
        if obs.shape != self._obs_shape:
            raise ValueError(f"obs has shape {obs.shape}, this policy takes ({self.obs_dim},)")
        self._obs1[:] = obs
        # x . 0 is NaN iff some x is NaN or inf (finite x * 0 is 0: no overflow, no false
        # alarm); ndarray.dot is the cheapest check measured right after an inference
        if not math.isfinite(self._obs1.dot(self._zeros)):
            raise ValueError(self._nonfinite(self._obs1))
        self._run(self._run_args[self._cur], self._run_opts)
        self._cur ^= self._flip
        return self._act1.copy()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """A batch: obs (B, obs_dim) -> actions (B, action_dim); its own recurrent state."""
        x = np.asarray(obs)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs has shape {x.shape}, act_batch takes (B, {self.obs_dim})")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if not np.isfinite(x).all():
            row = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
            raise ValueError(f"row {row}: {self._nonfinite(x[row])}")
        feed = {OBS: x}
        if self.recurrent:
            b = x.shape[0]
            if self._hb is None:
                self._hb = np.zeros((1, b, self._h[0].shape[-1]), np.float32)
            elif self._hb.shape[1] != b:
                raise ValueError(
                    f"act_batch got {b} rows but its recurrent state holds {self._hb.shape[1]}; "
                    "call reset() to start a new batch"
                )
            feed[H_IN] = self._hb
            action, self._hb = self._sess.run(self._out_names, feed)
            return action
        return self._sess.run(self._out_names, feed)[0]

    def _nonfinite(self, row: np.ndarray) -> str:
        """Which parts of the observation hold NaN or inf."""
        bad = np.flatnonzero(~np.isfinite(row))
        parts, start = [], 0
        for name, size in self.contract.obs_layout:
            hit = bad[(bad >= start) & (bad < start + size)]
            if len(hit):
                parts.append(f"{name}[{','.join(str(i - start) for i in hit[:4])}]")
            start += size
        return f"obs has {len(bad)} non-finite value(s) (NaN/inf) in {', '.join(parts[:6])}"
