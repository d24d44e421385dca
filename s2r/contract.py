"""The policy contract: what an exported policy promises the robot that runs it.

Written by the exporter into the ONNX file's metadata_props (every value a string, JSON for
structured ones) and read by the deploy side from the file alone. numpy-free and torch-free.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

CONTRACT_VERSION = 1


class ContractError(ValueError):
    """A policy whose contract is missing, malformed, or does not match the robot."""


@dataclass
class PolicyContract:
    robot: str
    task: str
    kind: str  # 'teacher' | 'student'
    arch: str  # 'mlp' | 'gru'
    obs_dim: int
    action_dim: int
    obs_layout: list[tuple[str, int]]  # parts of the observation vector in order
    frame_layout: list[tuple[str, int]]  # one proprioceptive frame
    history: int  # frames in the observation, newest first
    joint_names: list[str]
    default_q: list[float]
    kp: list[float]
    kd: list[float]
    action_scale: float
    ema: float
    control_dt: float
    physics_dt: float
    action_lag_steps: int
    command: str  # 'trigger' | 'velocity'
    stages: list[str]
    recurrent_state: list[int] = field(default_factory=list)  # e.g. [1, 1, 128] for a GRU
    s2r_version: str = ""
    checkpoint_sha256: str = ""
    contract_version: int = CONTRACT_VERSION

    def to_metadata(self) -> dict[str, str]:
        """Flat string map for ONNX metadata_props."""
        out = {}
        for k, v in asdict(self).items():
            out[f"s2r.{k}"] = v if isinstance(v, str) else json.dumps(v)
        return out

    @classmethod
    def from_metadata(cls, meta: dict[str, str]) -> PolicyContract:
        """Parse metadata_props; a clear error names any missing or malformed key."""
        kw = {}
        for name, f in cls.__dataclass_fields__.items():
            key = f"s2r.{name}"
            if key not in meta:
                if name in _OPTIONAL:
                    continue
                raise ContractError(f"policy metadata is missing {key!r}: not an s2r export?")
            raw = meta[key]
            if f.type in ("str",):
                kw[name] = raw
                continue
            try:
                kw[name] = json.loads(raw)
            except json.JSONDecodeError:
                raise ContractError(f"policy metadata {key!r} is not valid JSON: {raw!r}") from None
        c = cls(**kw)
        c.obs_layout = [tuple(x) for x in c.obs_layout]
        c.frame_layout = [tuple(x) for x in c.frame_layout]
        if c.contract_version != CONTRACT_VERSION:
            raise ContractError(
                f"contract version {c.contract_version}, expected {CONTRACT_VERSION}"
            )
        if sum(s for _, s in c.obs_layout) != c.obs_dim:
            raise ContractError("obs_layout sizes do not add up to obs_dim")
        return c

    def check_robot(self, robot_name: str, joint_names: list[str] | tuple[str, ...]) -> None:
        """Refuse a policy made for another robot or joint order."""
        if self.robot != robot_name:
            raise ContractError(f"policy is for robot {self.robot!r}, not {robot_name!r}")
        if list(self.joint_names) != list(joint_names):
            raise ContractError(
                "policy joint order differs from the robot's: "
                f"{self.joint_names} vs {list(joint_names)}"
            )
        if self.action_dim != len(joint_names):
            raise ContractError(
                f"policy has {self.action_dim} actions for {len(joint_names)} joints"
            )


_OPTIONAL = {"recurrent_state", "s2r_version", "checkpoint_sha256", "contract_version"}
