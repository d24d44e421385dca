"""Domain randomization as plain configuration (SPEC §4, Walk-These-Ways released values)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

RESAMPLE = ("env", "reset", "interval", "global", "step")
# per-env parameters (randomization.sample.PARAM_ITEMS) may use any schedule but 'step';
# the others have a fixed one ('reset' is accepted for the noise items: saved configs)
_FIXED_SCHEDULE = {
    "push": ("interval",),
    "reset_joint_scale": ("reset",),
    "reset_base_vel": ("reset",),
    "noise_gravity": ("step", "reset"),
    "noise_q": ("step", "reset"),
    "noise_qd": ("step", "reset"),
}


class RandomizationError(ValueError):
    """A randomization configuration that makes no physical sense."""


@dataclass(frozen=True)
class Param:
    """One randomized quantity: U[lo, hi], when it is drawn, and whether it is on."""

    lo: float
    hi: float
    enabled: bool = True
    # env: once at creation; reset: every reset of the env; interval: every reset and every
    # interval_s of episode time; global: one value for all envs, every interval_s of wall
    # (simulated) time; step: drawn afresh every control step (observation noise)
    resample: str = "env"
    interval_s: float = 0.0  # for 'interval' and 'global'
    doc: str = ""

    def nominal(self, default: float) -> tuple[float, float]:
        return (self.lo, self.hi) if self.enabled else (default, default)


def _p(lo, hi, enabled=True, resample="env", interval_s=0.0, doc=""):
    return field(default_factory=lambda: Param(lo, hi, enabled, resample, interval_s, doc))


@dataclass(frozen=True)
class RandomizationConfig:
    """Every item of SPEC §4; defaults are the Walk-These-Ways released values."""

    friction: Param = _p(0.1, 3.0, doc="ground/robot friction coefficient")
    restitution: Param = _p(0.0, 0.4, doc="coefficient of restitution (contact damping)")
    added_mass: Param = _p(-1.0, 3.0, doc="kg added to the base")
    com_offset: Param = _p(-0.15, 0.15, enabled=False, doc="m, base centre-of-mass shift per axis")
    motor_strength: Param = _p(
        0.9, 1.1, resample="interval", interval_s=4.0, doc="torque multiplier, one for all joints"
    )
    motor_offset: Param = _p(
        -0.02,
        0.02,
        resample="interval",
        interval_s=4.0,
        doc="rad per joint, encoder error: PD and observation see q + offset",
    )
    kp_factor: Param = _p(
        0.8, 1.3, enabled=False, resample="interval", interval_s=4.0, doc="Kp multiplier"
    )
    kd_factor: Param = _p(
        0.5, 1.5, enabled=False, resample="interval", interval_s=4.0, doc="Kd multiplier"
    )
    gravity_offset: Param = _p(
        -1.0, 1.0, resample="global", interval_s=8.0, doc="m/s^2 per axis, the same for all envs"
    )
    action_lag: Param = _p(6, 6, resample="env", doc="physics steps of action delay (int)")
    push: Param = _p(
        -0.5,
        0.5,
        enabled=False,
        resample="interval",
        interval_s=15.0,
        doc="m/s added to the base xy velocity",
    )
    reset_joint_scale: Param = _p(0.5, 1.5, resample="reset", doc="default pose multiplier")
    reset_base_vel: Param = _p(-0.5, 0.5, resample="reset", doc="m/s, rad/s per axis at reset")
    noise_gravity: Param = _p(-0.05, 0.05, resample="step", doc="obs noise, projected gravity")
    noise_q: Param = _p(-0.01, 0.01, resample="step", doc="obs noise, rad")
    noise_qd: Param = _p(-1.5, 1.5, resample="step", doc="obs noise, rad/s")

    def validate(self) -> RandomizationConfig:
        """Refuse ranges that make no physical sense; returns self."""
        for f in fields(self):
            p: Param = getattr(self, f.name)
            if not isinstance(p, Param):
                raise RandomizationError(f"{f.name}: expected a parameter, got {p!r}")
            for key in ("lo", "hi", "interval_s"):
                v = getattr(p, key)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise RandomizationError(f"{f.name}: {key} must be a finite number, got {v!r}")
            if not isinstance(p.enabled, bool):
                raise RandomizationError(f"{f.name}: enabled must be true or false")
            if p.lo > p.hi:
                raise RandomizationError(f"{f.name}: lo {p.lo} > hi {p.hi}")
            if p.resample not in RESAMPLE:
                raise RandomizationError(f"{f.name}: resample {p.resample!r} not in {RESAMPLE}")
            allowed = _FIXED_SCHEDULE.get(f.name, ("env", "reset", "interval", "global"))
            if p.resample not in allowed:
                raise RandomizationError(
                    f"{f.name}: resample {p.resample!r} not possible; use {' or '.join(allowed)}"
                )
            if p.resample in ("interval", "global") and p.enabled and p.interval_s <= 0:
                raise RandomizationError(
                    f"{f.name}: resample {p.resample!r} needs interval_s > 0, got {p.interval_s}"
                )
        if self.friction.enabled and self.friction.lo <= 0:
            raise RandomizationError(f"friction must be > 0, got lo {self.friction.lo}")
        if self.restitution.enabled and not (0 <= self.restitution.lo and self.restitution.hi < 1):
            raise RandomizationError("restitution must lie in [0, 1)")
        for name in ("motor_strength", "kp_factor", "kd_factor", "reset_joint_scale"):
            p = getattr(self, name)
            if p.enabled and p.lo <= 0:
                raise RandomizationError(f"{name} must be > 0, got lo {p.lo}")
        for name in ("noise_gravity", "noise_q", "noise_qd"):
            p = getattr(self, name)
            if p.enabled and (p.lo > 0 or p.hi < 0):
                raise RandomizationError(
                    f"{name}: observation noise must have a range around 0, got [{p.lo}, {p.hi}]"
                )
        if self.action_lag.enabled and (
            self.action_lag.lo < 0
            or self.action_lag.lo != int(self.action_lag.lo)
            or self.action_lag.hi != int(self.action_lag.hi)
        ):
            raise RandomizationError("action_lag is a whole, non-negative number of physics steps")
        return self

    def check_mass(self, base_mass: float) -> None:
        """Refuse an added mass that would make the base mass non-positive."""
        if self.added_mass.enabled and base_mass + self.added_mass.lo <= 0:
            raise RandomizationError(
                f"added_mass lo {self.added_mass.lo} kg would make the base mass "
                f"{base_mass + self.added_mass.lo:.3f} kg <= 0 ({base_mass:.3f} kg nominal)"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, base: RandomizationConfig | None = None) -> RandomizationConfig:
        """Overrides of `base` (default: the 'wtw' values), item -> {lo, hi, enabled, ...}."""
        if not isinstance(data, dict):
            raise RandomizationError("a randomization is an object of item -> {lo, hi, ...}")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise RandomizationError(
                f"unknown randomization items: {sorted(unknown)}; known: {', '.join(sorted(known))}"
            )
        base = base or cls()
        kw = {f.name: getattr(base, f.name) for f in fields(cls)}
        for name, value in data.items():
            if not isinstance(value, dict):
                raise RandomizationError(f"{name}: expected an object of lo/hi/enabled/...")
            try:
                kw[name] = replace(getattr(base, name), **value)
            except TypeError as e:
                raise RandomizationError(f"{name}: {e}") from None
        return cls(**kw).validate()


def preset_off() -> RandomizationConfig:
    """Everything off: nominal physics, no noise, no lag beyond the released fixed 30 ms."""
    cfg = RandomizationConfig()
    kw = {f.name: replace(getattr(cfg, f.name), enabled=False) for f in fields(cfg)}
    kw["action_lag"] = replace(cfg.action_lag, enabled=True)  # fixed 6 steps, as released
    return RandomizationConfig(**kw)


def preset_wide() -> RandomizationConfig:
    """Wider evaluation ranges than training, with the released-off items switched on."""
    c = RandomizationConfig()
    return RandomizationConfig(
        friction=replace(c.friction, lo=0.05, hi=3.5),
        restitution=replace(c.restitution, hi=0.6),
        added_mass=replace(c.added_mass, lo=-1.5, hi=4.0),
        com_offset=replace(c.com_offset, enabled=True, lo=-0.05, hi=0.05),
        motor_strength=replace(c.motor_strength, lo=0.8, hi=1.2),
        motor_offset=replace(c.motor_offset, lo=-0.04, hi=0.04),
        kp_factor=replace(c.kp_factor, enabled=True),
        kd_factor=replace(c.kd_factor, enabled=True),
        gravity_offset=replace(c.gravity_offset, lo=-2.0, hi=2.0),
        action_lag=replace(c.action_lag, lo=4, hi=8),
        push=replace(c.push, enabled=True),
    ).validate()


PRESETS = {"wtw": RandomizationConfig, "off": preset_off, "wide": preset_wide}


def load_randomization(name_or_file: str | Path | None) -> RandomizationConfig:
    """A preset by name ('wtw', 'off', 'wide') or a JSON file of overrides.

    The file holds item -> {lo, hi, enabled, resample, interval_s} overrides on the 'wtw'
    preset, or on the preset named by an optional top-level "preset" key.
    """
    if name_or_file is None:
        return RandomizationConfig().validate()
    if isinstance(name_or_file, str) and name_or_file in PRESETS:
        return PRESETS[name_or_file]().validate()
    path = Path(name_or_file)
    if not path.is_file():
        raise RandomizationError(
            f"{name_or_file!r} is neither a preset ({', '.join(PRESETS)}) nor a JSON file"
        )
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise RandomizationError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise RandomizationError(f"{path}: expected a JSON object of item -> overrides")
    data = dict(data)
    preset = data.pop("preset", "wtw")
    if preset not in PRESETS:
        raise RandomizationError(f"{path}: unknown preset {preset!r}; use {', '.join(PRESETS)}")
    try:
        return RandomizationConfig.from_dict(data, base=PRESETS[preset]())
    except RandomizationError as e:
        raise RandomizationError(f"{path}: {e}") from None
