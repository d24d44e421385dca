"""Checkpoints: atomic writes, clear errors, and rebuilding the policy from a file alone.

A checkpoint is a dict saved with torch.save: format 's2r-checkpoint', kind 'teacher' or
'student', the actor's architecture (arch, obs_dim, act_dim, hidden, frame_dim), its
state_dict (normalizer included), the env config and randomization it was trained with,
and, for resuming, optimizer states, RNG states and the step counter.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import torch

FORMAT = "s2r-checkpoint"
VERSION = 1


class CheckpointError(RuntimeError):
    """A missing, corrupt or mismatched checkpoint."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write data to path so that a crash leaves either the old or the new file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    """Atomically save a checkpoint dict (adds format and version)."""
    payload = {"format": FORMAT, "version": VERSION, **payload}
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint file, or the newest 'checkpoint.pt'/'policy.pt' in a run directory."""
    p = Path(path)
    if p.is_dir():
        for name in ("checkpoint.pt", "policy.pt"):
            if (p / name).is_file():
                return p / name
        raise CheckpointError(f"{p} holds no checkpoint.pt or policy.pt")
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist")
    return p


def load_checkpoint(path: str | os.PathLike, kind: str | None = None) -> dict:
    """Load and check a checkpoint; raises CheckpointError with the reason, never torch's."""
    p = resolve(path)
    try:
        data = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # truncated zip, wrong file type, unpickling failure
        raise CheckpointError(
            f"checkpoint {p} is corrupt or not an s2r checkpoint "
            f"({type(e).__name__}: {str(e)[:120]})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{p} is not an s2r checkpoint (no format tag)")
    if data.get("version") != VERSION:
        raise CheckpointError(
            f"{p}: checkpoint version {data.get('version')}, this s2r reads {VERSION}"
        )
    if kind is not None and data.get("kind") != kind:
        raise CheckpointError(f"{p} is a {data.get('kind')} checkpoint, expected a {kind}")
    for key in ("kind", "arch", "obs_dim", "act_dim", "actor", "task"):
        if key not in data:
            raise CheckpointError(f"{p} lacks {key!r}")
    data["_path"] = str(p)
    return data


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def build_actor(ckpt: dict) -> torch.nn.Module:
    """Rebuild the checkpoint's actor (MLPActor, MLPStudent or GRUStudent) with its weights."""
    from student.modules import GRUStudent, MLPStudent
    from teacher.modules import MLPActor

    arch, kind = ckpt["arch"], ckpt["kind"]
    hidden = tuple(ckpt.get("hidden", (256, 128, 64)))
    if arch == "gru":
        net = GRUStudent(
            ckpt["obs_dim"],
            ckpt["act_dim"],
            ckpt["frame_dim"],
            hidden_size=hidden[0],
            head=hidden[1:],
        )
    elif kind == "student":
        net = MLPStudent(ckpt["obs_dim"], ckpt["act_dim"], hidden, ckpt.get("frame_dim", 0))
    else:
        net = MLPActor(ckpt["obs_dim"], ckpt["act_dim"], hidden)
    try:
        net.load_state_dict(ckpt["actor"])
    except RuntimeError as e:
        raise CheckpointError(
            f"{ckpt.get('_path', 'checkpoint')}: weights do not match the "
            f"declared {arch} network ({str(e)[:200]})"
        ) from None
    net.eval()
    return net
