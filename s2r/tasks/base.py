"""How a stage-wise task is declared: stages, transition rules, reward and cost terms as data.

A task file builds a `Task` from the term library below; every term is a small `Expr` that
maps a batched `SimState` to an (n,) array and knows its own formula text (for `s2r tasks`).
Nothing here loops over environments.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from s2r.robots import RobotSpec


@dataclass
class SimState:
    """Batched state of n environments, everything a term may read."""

    height: np.ndarray  # (n,) base height
    rot: np.ndarray  # (n,3,3) body-to-world rotation; columns are x_B, y_B, z_B in world
    lin_vel: np.ndarray  # (n,3) body-frame linear velocity
    ang_vel: np.ndarray  # (n,3) body-frame angular velocity
    q: np.ndarray  # (n,J)
    qd: np.ndarray  # (n,J)
    tau: np.ndarray  # (n,J) applied joint torques
    foot_contact: np.ndarray  # (n,F) bool, force > 10 N
    foot_force: np.ndarray  # (n,F) N
    link_contact: dict[str, np.ndarray]  # group -> (n,) bool, force > 1 N
    link_each: dict[str, np.ndarray]  # group -> (n, links) bool, per link of the group
    t: np.ndarray  # (n,) episode time, s
    stage: np.ndarray  # (n,) int
    stage_time: np.ndarray  # (n,) time in the current stage, s
    start_time: np.ndarray  # (n,) s
    turn: np.ndarray  # (n,) accumulated rotation about the task's turn axis, rad
    command: np.ndarray  # (n,C) the task's command input
    robot: RobotSpec
    q_default: np.ndarray  # (J,)
    q_min: np.ndarray
    q_max: np.ndarray
    # (n,) bool: the half turn happened in this episode's turn stages (latched by the env)
    half_turned: np.ndarray | None = None
    # (n,F) bool: foot (or its calf) force > 1 N, the privileged-state contact
    foot_touch: np.ndarray | None = None

    @property
    def gravity_b(self) -> np.ndarray:
        """World -z (gravity direction) in the body frame, (n,3)."""
        return -self.rot[:, 2, :]


@dataclass(frozen=True)
class Expr:
    """A vectorized formula over a SimState with a printable description."""

    text: str
    fn: Callable[[SimState], np.ndarray]

    def __call__(self, s: SimState) -> np.ndarray:
        return np.asarray(self.fn(s), dtype=np.float64)

    def __and__(self, other: Expr) -> Expr:
        return Expr(f"({self.text}) and ({other.text})", lambda s: (self(s) > 0) & (other(s) > 0))

    def __or__(self, other: Expr) -> Expr:
        return Expr(f"({self.text}) or ({other.text})", lambda s: (self(s) > 0) | (other(s) > 0))

    def __invert__(self) -> Expr:
        return Expr(f"not ({self.text})", lambda s: ~(self(s) > 0))


@dataclass(frozen=True)
class Transition:
    src: str
    dst: str
    when: Expr


@dataclass(frozen=True)
class RewardTerm:
    name: str
    per_stage: dict[str, Expr]  # a stage missing here gives 0
    preference: float = 1.0


@dataclass(frozen=True)
class CostTerm:
    name: str
    per_stage: dict[str, Expr]  # a stage missing here outputs the threshold
    threshold: float


@dataclass(frozen=True)
class Task:
    """A stage-wise task. See s2r/tasks/go1_backflip.py for the template."""

    name: str
    robot: str
    stages: tuple[str, ...]
    transitions: tuple[Transition, ...]
    rewards: tuple[RewardTerm, ...]
    costs: tuple[CostTerm, ...]
    episode_s: float
    fail: Expr
    success: Expr  # evaluated at episode end on envs that did not fail
    command: str = "trigger"  # 'trigger' (one-hot of 3) or 'velocity' (vx, vy, wz)
    start_time: tuple[float, float] = (0.0, 5.0)
    turn_axis: int = 1  # body axis of the acrobatic rotation (0 x, 1 y)
    turn_sign: float = -1.0  # +1 or -1: the direction that counts as progress
    turn_stages: tuple[str, ...] = ()
    # latched once per episode while in turn_stages; read by `half_turned()` terms
    half_turn_when: Expr | None = None
    # the stage whose entry triggers the command one-hot (default: the second stage)
    trigger_stage: str | None = None
    description: str = ""

    @property
    def num_rewards(self) -> int:
        return len(self.rewards)

    @property
    def num_costs(self) -> int:
        return len(self.costs)

    def stage_index(self, name: str) -> int:
        return self.stages.index(name)

    def validate(self) -> Task:
        """Check that every stage named in rules and terms exists."""
        names = set(self.stages)
        for tr in self.transitions:
            for st in (tr.src, tr.dst):
                if st not in names:
                    raise ValueError(f"{self.name}: transition names unknown stage {st!r}")
        for term in (*self.rewards, *self.costs):
            for st in term.per_stage:
                if st not in names:
                    raise ValueError(f"{self.name}: term {term.name} names unknown stage {st!r}")
        for st in self.turn_stages:
            if st not in names:
                raise ValueError(f"{self.name}: turn stage {st!r} unknown")
        if self.trigger_stage is not None and self.trigger_stage not in names:
            raise ValueError(f"{self.name}: trigger stage {self.trigger_stage!r} unknown")
        if self.half_turn_when is not None and not self.turn_stages:
            raise ValueError(f"{self.name}: half_turn_when needs turn_stages to latch in")
        return self

    @property
    def trigger_index(self) -> int:
        """Index of the stage whose entry is the command trigger."""
        return (
            self.stage_index(self.trigger_stage)
            if self.trigger_stage
            else min(1, len(self.stages) - 1)
        )

    def advance(self, stage: np.ndarray, s: SimState) -> tuple[np.ndarray, np.ndarray]:
        """(new stage, moved): at most one transition per env, the first that holds in
        declaration order among those leaving the env's current stage."""
        new = stage.copy()
        moved = np.zeros(len(stage), dtype=bool)
        for tr in self.transitions:
            cand = (stage == self.stage_index(tr.src)) & ~moved
            if not cand.any():
                continue
            go = cand & (tr.when(s) > 0)
            new[go] = self.stage_index(tr.dst)
            moved |= go
        return new, moved

    def cost_defined(self) -> np.ndarray:
        """(nstage, ncost) bool: True where the cost has a formula (elsewhere it outputs d)."""
        return np.array([[st in c.per_stage for c in self.costs] for st in self.stages], dtype=bool)

    def stage_mask(self, stage: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        idx = [self.stage_index(n) for n in names]
        return np.isin(stage, idx)


def evaluate_stagewise(
    terms,
    stage: np.ndarray,
    s: SimState,
    stages: tuple[str, ...],
    missing: Callable[[object], float],
    cache: dict | None = None,
) -> np.ndarray:
    """(n, len(terms)) values: each env gets its own stage's formula of each term.

    A formula object used by several stages or terms is evaluated once per call (or once per
    `cache`, a dict the caller may share between calls with the same state and stages); the
    term library returns one object per distinct formula.
    """
    cache = {} if cache is None else cache
    masks: dict[str, np.ndarray] = cache.setdefault("__masks__", {})
    out = np.empty((len(stage), len(terms)))
    for k, term in enumerate(terms):
        col = np.full(len(stage), missing(term), dtype=np.float64)
        for st_name, expr in term.per_stage.items():
            mask = masks.get(st_name)
            if mask is None:
                mask = masks[st_name] = stage == stages.index(st_name)
            if mask.any():
                val = cache.get(id(expr))
                if val is None:
                    val = cache[id(expr)] = expr(s)
                col[mask] = val[mask]
        out[:, k] = col
    return out


def _memo(fn):
    """One Expr object per distinct call of a term constructor (unhashable args: no cache)."""
    cached = functools.lru_cache(maxsize=None)(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kw):
        try:
            return cached(*args, **kw)
        except TypeError:
            return fn(*args, **kw)

    return wrapper


# ---------------------------------------------------------------- term library
def _angle_to_world_z(s: SimState, axis: int) -> np.ndarray:
    return np.arccos(np.clip(s.rot[:, 2, axis], -1.0, 1.0))


@_memo
def height_near(target: float) -> Expr:
    return Expr(f"-|p_z - {target}|", lambda s: -np.abs(s.height - target))


@_memo
def height_capped(cap: float) -> Expr:
    return Expr(f"1[p_z <= {cap}] * p_z", lambda s: (s.height <= cap) * s.height)


@_memo
def upright() -> Expr:
    return Expr("-angle(z_B, z_W)", lambda s: -_angle_to_world_z(s, 2))


@_memo
def axis_horizontal(axis: int) -> Expr:
    a = "xyz"[axis]
    return Expr(
        f"-|angle({a}_B, z_W) - pi/2|", lambda s: -np.abs(_angle_to_world_z(s, axis) - np.pi / 2)
    )


@_memo
def still() -> Expr:
    return Expr(
        "-(v_x^2 + v_y^2 + w_z^2)",
        lambda s: -(s.lin_vel[:, 0] ** 2 + s.lin_vel[:, 1] ** 2 + s.ang_vel[:, 2] ** 2),
    )


@_memo
def spin(axis: int, sign: float, until_turn: float = 2 * np.pi) -> Expr:
    a = "xyz"[axis]
    sg = "-" if sign < 0 else "+"
    return Expr(
        f"{sg}w_{a} until a full turn", lambda s: sign * s.ang_vel[:, axis] * (s.turn < until_turn)
    )


@_memo
def turn_progress(total: float) -> Expr:
    return Expr(
        f"min(turn, {total:.2f}) / {total:.2f}", lambda s: np.minimum(s.turn, total) / total
    )


@_memo
def energy() -> Expr:
    return Expr("-mean_j tau_j^2", lambda s: -np.mean(s.tau**2, axis=1))


@_memo
def style() -> Expr:
    return Expr(
        "-mean_j (q_j - q_default_j)^2", lambda s: -np.mean((s.q - s.q_default) ** 2, axis=1)
    )


@_memo
def track_velocity() -> Expr:
    return Expr(
        "-(|v_xy - v*_xy|^2 + (w_z - w*_z)^2)",
        lambda s: (
            -(
                np.sum((s.lin_vel[:, :2] - s.command[:, :2]) ** 2, axis=1)
                + (s.ang_vel[:, 2] - s.command[:, 2]) ** 2
            )
        ),
    )


@_memo
def pitch_near(angle: float) -> Expr:
    """Nose-down pitch target: x_B's angle below horizontal close to `angle`."""
    return Expr(
        f"-|asin(-x_B.z) - {angle:.2f}|",
        lambda s: -np.abs(np.arcsin(np.clip(-s.rot[:, 2, 0], -1, 1)) - angle),
    )


@_memo
def inverted() -> Expr:
    return Expr("-angle(z_B, -z_W)", lambda s: -(np.pi - _angle_to_world_z(s, 2)))


# costs
@_memo
def rear_feet_off(rear: tuple[int, ...]) -> Expr:
    r = list(rear)
    return Expr("1 - mean(rear foot contact)", lambda s: 1.0 - s.foot_contact[:, r].mean(axis=1))


@_memo
def feet_off(feet: tuple[int, ...], text: str) -> Expr:
    f = list(feet)
    return Expr(text, lambda s: s.foot_contact[:, f].mean(axis=1))


@_memo
def link_contact(groups: tuple[str, ...]) -> Expr:
    return Expr(
        f"1[{'|'.join(groups)} contact]",
        lambda s: np.any([s.link_contact[g] for g in groups], axis=0).astype(float),
    )


@_memo
def joint_pos_violation() -> Expr:
    return Expr(
        "mean_j 1[q_j outside [q_min, q_max]]",
        lambda s: ((s.q < s.q_min) | (s.q > s.q_max)).mean(axis=1),
    )


@_memo
def joint_vel_violation(limit: float) -> Expr:
    return Expr(f"mean_j 1[|qd_j| > {limit}]", lambda s: (np.abs(s.qd) > limit).mean(axis=1))


@_memo
def torque_violation(limit: float) -> Expr:
    return Expr(f"mean_j 1[|tau_j| > {limit}]", lambda s: (np.abs(s.tau) > limit).mean(axis=1))


# conditions
@_memo
def after_start() -> Expr:
    return Expr("t > start_time", lambda s: s.t > s.start_time)


@_memo
def height_at_least(h: float) -> Expr:
    return Expr(f"p_z >= {h}", lambda s: s.height >= h)


@_memo
def height_at_most(h: float) -> Expr:
    return Expr(f"p_z <= {h}", lambda s: s.height <= h)


@_memo
def feet_down(frac: float, feet: tuple[int, ...] | None = None) -> Expr:
    sel = slice(None) if feet is None else list(feet)
    return Expr(
        f"mean(foot contact) >= {frac}", lambda s: s.foot_contact[:, sel].mean(axis=1) >= frac
    )


@_memo
def feet_up(frac: float) -> Expr:
    return Expr(f"mean(foot contact) < {frac}", lambda s: s.foot_contact.mean(axis=1) < frac)


@_memo
def any_foot_down() -> Expr:
    return Expr("any foot contact", lambda s: s.foot_contact.any(axis=1))


@_memo
def half_turn(axis_fwd: int = 0) -> Expr:
    a = "xyz"[axis_fwd]
    return Expr(
        f"{a}_B.z < 0 and z_B.z < 0", lambda s: (s.rot[:, 2, axis_fwd] < 0) & (s.rot[:, 2, 2] < 0)
    )


@_memo
def half_turned(when: Expr | None = None) -> Expr:
    """The latched half turn of this episode: `when` (the task's half_turn_when) held once."""

    def fn(s: SimState) -> np.ndarray:
        if s.half_turned is None:
            return np.zeros(len(s.height), dtype=bool)
        return s.half_turned

    text = f"half turn done ({when.text} held once)" if when is not None else "half turn done"
    return Expr(text, fn)


@_memo
def turned(angle: float) -> Expr:
    return Expr(f"turn >= {angle:.2f}", lambda s: s.turn >= angle)


@_memo
def upside_down() -> Expr:
    return Expr("z_B.z < 0", lambda s: s.rot[:, 2, 2] < 0)


@_memo
def upright_within(cos_min: float) -> Expr:
    return Expr(f"z_B.z >= {cos_min}", lambda s: s.rot[:, 2, 2] >= cos_min)


@_memo
def stage_time_over(sec: float) -> Expr:
    return Expr(f"stage time > {sec}", lambda s: s.stage_time > sec)


@_memo
def time_over(sec: float) -> Expr:
    return Expr(f"t > start_time + {sec}", lambda s: s.t > s.start_time + sec)


@_memo
def in_stages(task_stages: tuple[str, ...], names: tuple[str, ...]) -> Expr:
    idx = [task_stages.index(n) for n in names]
    return Expr(f"stage in {{{', '.join(names)}}}", lambda s: np.isin(s.stage, idx))


@_memo
def reached(task_stages: tuple[str, ...], name: str) -> Expr:
    i = task_stages.index(name)
    return Expr(f"stage >= {name}", lambda s: s.stage >= i)


@_memo
def gait_mismatch(group: str, hz: float) -> Expr:
    """Fraction of the group's two links whose contact disagrees with an alternating gait."""

    def fn(s: SimState) -> np.ndarray:
        phase = (np.floor(2 * hz * s.stage_time) % 2).astype(bool)  # (n,)
        c = s.link_each[group]  # (n, 2)
        want = np.stack([phase, ~phase], axis=1)
        return (c != want).mean(axis=1)

    return Expr(f"mean 1[{group} contact != {hz:g} Hz alternating pattern]", fn)
