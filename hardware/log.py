"""The deployment log: DIR/meta.json, DIR/ticks.csv (500 Hz), DIR/policy.csv (50 Hz).

Written incrementally: rows are formatted as they come and the files flushed at least every
`flush_s` (0.5 s) and fsync'ed about every second by a small thread, so a crash loses at most
the last second. meta.json is rewritten atomically (at start, on the trigger, at the end).
`read_log` reads a finished log or one cut short (an incomplete last line, a run that never
wrote its end record) with warnings. Format: docs/deploy_log.md.
"""

from __future__ import annotations

import json
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "s2r-deploy-log"
VERSION = 1
SCALARS = {"t": "%.6f", "tick": "%d", "safety_state": "%d", "faults": "%d", "fresh": "%d",
           "latency_us": "%.1f"}  # fmt: skip
_GROUP = re.compile(r"^(.*)_(\d+)$")


class DeployLogError(ValueError):
    """A log directory that cannot be read (missing or corrupt meta.json, no ticks.csv)."""


def tick_columns(num_joints: int, num_feet: int, truth: bool) -> list[tuple[str, int]]:
    """(group, size) of ticks.csv in order; `truth` adds the mock's base_pos and base_quat."""
    J = num_joints
    cols = [("t", 1), ("tick", 1), ("safety_state", 1), ("faults", 1), ("fresh", 1),
            ("q", J), ("dq", J),
            ("tau_est", J), ("quat", 4), ("gyro", 3), ("acc", 3), ("foot_force", num_feet),
            ("q_des", J), ("dq_des", J), ("kp", J), ("kd", J), ("tau_ff", J)]  # fmt: skip
    return cols + ([("base_pos", 3), ("base_quat", 4)] if truth else [])


def policy_columns(obs_dim: int, act_dim: int, cmd_dim: int = 3) -> list[tuple[str, int]]:
    return [("t", 1), ("tick", 1), ("obs", obs_dim), ("action", act_dim),
            ("command", cmd_dim), ("latency_us", 1)]  # fmt: skip


def _header(cols: list[tuple[str, int]]) -> tuple[str, str]:
    names, fmts = [], []
    for g, n in cols:
        if n == 1 and g in SCALARS:
            names.append(g)
            fmts.append(SCALARS[g])
        else:
            names += [f"{g}_{i}" for i in range(n)]
            fmts += ["%.7g"] * n
    return ",".join(names) + "\n", ",".join(fmts) + "\n"


def write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_jsonable))
    os.replace(tmp, path)


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple | set):
        return list(o)
    return str(o)


class _CsvStream:
    def __init__(self, path: Path, cols: list[tuple[str, int]]):
        self.cols = cols
        self.width = sum(n for _, n in cols)
        header, self.fmt = _header(cols)
        self.f = open(path, "w", buffering=1 << 20)  # noqa: SIM115 - closed by the writer
        self.f.write(header)
        self.rows = 0

    def write(self, values: list) -> None:
        flat = np.concatenate([np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in values])
        if flat.size != self.width:
            raise ValueError(f"row of {flat.size} values, expected {self.width}")
        self.f.write(self.fmt % tuple(flat.tolist()))
        self.rows += 1


class DeployLogWriter:
    """Writes one deployment log directory."""

    def __init__(
        self, directory: str | Path, meta: dict, tick_cols: list[tuple[str, int]],
        policy_cols: list[tuple[str, int]], flush_s: float = 0.5,
    ):  # fmt: skip
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.meta = {"format": FORMAT, "version": VERSION, **meta, "complete": False,
                     "tick_columns": tick_cols, "policy_columns": policy_cols}  # fmt: skip
        write_json_atomic(self.dir / "meta.json", self.meta)
        self.ticks = _CsvStream(self.dir / "ticks.csv", tick_cols)
        self.policy = _CsvStream(self.dir / "policy.csv", policy_cols)
        self.flush_s = flush_s
        self._last_flush = time.perf_counter()
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._syncer = threading.Thread(target=self._sync_loop, daemon=True, name="log-fsync")
        self._syncer.start()

    def tick_row(self, values: list) -> None:
        self.ticks.write(values)

    def policy_row(self, values: list) -> None:
        self.policy.write(values)

    def maybe_flush(self, now: float) -> None:
        """Flush to the OS when `flush_s` has passed (cheap: one write of buffered rows)."""
        if now - self._last_flush >= self.flush_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        with self._lock:
            self.ticks.f.flush()
            self.policy.f.flush()

    def _sync_loop(self) -> None:  # fsync releases the GIL: no stall of the control loop
        while not self._closed.wait(1.0):
            with self._lock:
                fds = [s.f.fileno() for s in (self.ticks, self.policy) if not s.f.closed]
            for fd in fds:
                try:
                    os.fsync(fd)
                except OSError:
                    pass

    def update_meta(self, **kv: Any) -> None:
        self.meta.update(kv)
        write_json_atomic(self.dir / "meta.json", self.meta)

    def close(self, **final: Any) -> None:
        """Flush, close the CSVs and write the end record (`complete`: true) into meta.json."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._syncer.join(timeout=2.0)
        with self._lock:
            for s in (self.ticks, self.policy):
                s.f.flush()
                os.fsync(s.f.fileno())
                s.f.close()
        self.update_meta(**final, complete=True, tick_rows=self.ticks.rows,
                         policy_rows=self.policy.rows)  # fmt: skip


@dataclass
class DeployLog:
    """A read log: per CSV a dict group -> array ((N,) for scalars, (N, k) for groups)."""

    meta: dict
    ticks: dict[str, np.ndarray]
    policy: dict[str, np.ndarray]
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def num_ticks(self) -> int:
        return len(self.ticks.get("t", ()))


def _read_csv(path: Path, warnings: list[str]) -> tuple[dict[str, np.ndarray], bool]:
    text = path.read_text(errors="replace")
    if not text:
        warnings.append(f"{path.name} is empty (no header)")
        return {}, True
    lines = text.split("\n")
    header = lines[0].split(",")
    body = lines[1:]
    truncated = False
    if body and body[-1] == "":
        body.pop()
    elif body:  # the file does not end in a newline: the last row was being written
        warnings.append(f"{path.name}: incomplete last line dropped (row {len(body)})")
        body.pop()
        truncated = True
    width = len(header)
    rows = []
    for i, line in enumerate(body):
        parts = line.split(",")
        try:
            if len(parts) != width:
                raise ValueError
            rows.append([float(p) for p in parts])
        except ValueError:
            warnings.append(f"{path.name}: malformed row {i + 1}; read up to the row before")
            truncated = True
            break
    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), width)
    out: dict[str, np.ndarray] = {}
    groups: dict[str, list[int]] = {}
    for c, name in enumerate(header):
        m = _GROUP.match(name)
        if m and name not in SCALARS:
            groups.setdefault(m.group(1), []).append(c)
        else:
            out[name] = data[:, c]
    for g, idx in groups.items():
        out[g] = data[:, idx]
    for k in ("tick", "safety_state", "faults", "fresh"):
        if k in out:
            out[k] = out[k].astype(np.int64)
    return out, truncated


def read_log(directory: str | Path) -> DeployLog:
    """Read a deployment log directory (see docs/deploy_log.md)."""
    d = Path(directory)
    mpath = d / "meta.json"
    if not mpath.is_file():
        raise DeployLogError(f"{d} is not a deployment log: {mpath.name} is missing")
    try:
        meta = json.loads(mpath.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DeployLogError(f"{mpath} is corrupt: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DeployLogError(f"{mpath} is not an {FORMAT!r} file")
    if meta.get("version") != VERSION:
        raise DeployLogError(f"{mpath}: log version {meta.get('version')}, reader {VERSION}")
    if not (d / "ticks.csv").is_file():
        raise DeployLogError(f"{d}: ticks.csv is missing")
    warnings: list[str] = []
    ticks, t_trunc = _read_csv(d / "ticks.csv", warnings)
    if (d / "policy.csv").is_file():
        policy, p_trunc = _read_csv(d / "policy.csv", warnings)
    else:
        warnings.append("policy.csv is missing")
        policy, p_trunc = {}, True
    truncated = t_trunc or p_trunc
    if not meta.get("complete", False):
        warnings.append("meta.json has no end record: the run did not finish (crash or kill)")
        truncated = True
    return DeployLog(meta=meta, ticks=ticks, policy=policy, truncated=truncated, warnings=warnings)
