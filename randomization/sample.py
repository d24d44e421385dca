"""Pure functions: (configuration, random generator) -> per-env parameters -> model fields.

Nothing here holds state or touches a simulator: `sample_params` draws every per-env value,
`resample` redraws chosen items for chosen envs, `model_fields` turns parameters and a model's
nominal fields into the per-env model arrays a simulator writes.
"""

from __future__ import annotations

import math

import numpy as np

from .config import Param, RandomizationConfig

# items that change the MjModel; the rest act in the env (ctrl, obs, resets)
MODEL_ITEMS = (
    "friction",
    "restitution",
    "added_mass",
    "com_offset",
    "motor_strength",
    "kp_factor",
    "kd_factor",
    "gravity_offset",
)
INTERVAL_ITEMS = ("motor_strength", "motor_offset", "kp_factor", "kd_factor")
# every per-env parameter `sample_params` returns; each follows its Param.resample schedule
PARAM_ITEMS = (
    "friction",
    "restitution",
    "added_mass",
    "com_offset",
    "motor_strength",
    "motor_offset",
    "kp_factor",
    "kd_factor",
    "gravity_offset",
    "action_lag",
)
# the items whose values live in the actuators (gains) rather than in other model fields
ACTUATOR_ITEMS = ("motor_strength", "kp_factor", "kd_factor")


def _shape(name: str, n: int, njoint: int) -> tuple[int, ...]:
    if name == "motor_offset":
        return (n, njoint)
    if name in ("com_offset", "gravity_offset"):
        return (n, 3)
    return (n,)


_NOMINAL = {
    "friction": None,
    "restitution": 0.0,
    "added_mass": 0.0,
    "com_offset": 0.0,
    "motor_strength": 1.0,
    "motor_offset": 0.0,
    "kp_factor": 1.0,
    "kd_factor": 1.0,
    "gravity_offset": 0.0,
    "push": 0.0,
}


def draw(
    p: Param,
    shape: tuple[int, ...],
    rng: np.random.Generator,
    nominal: float | None,
    integer: bool = False,
) -> np.ndarray:
    """U[lo, hi] of the given shape, or the nominal value when the item is off."""
    if not p.enabled:
        return np.full(shape, np.nan if nominal is None else nominal)
    if integer:
        return rng.integers(int(p.lo), int(p.hi) + 1, size=shape).astype(np.float64)
    return rng.uniform(p.lo, p.hi, size=shape)


def sample_params(
    cfg: RandomizationConfig, rng: np.random.Generator, n: int, njoint: int
) -> dict[str, np.ndarray]:
    """Every per-env parameter (PARAM_ITEMS) for n envs; NaN friction = keep the model's own.

    A 'global' item has one value broadcast to every env. action_lag is an int64 count of
    physics steps, 0 when the item is off.
    """
    out = {}
    for name in PARAM_ITEMS:
        p = getattr(cfg, name)
        integer = name == "action_lag"
        nominal = 0.0 if integer else _NOMINAL[name]
        shape = _shape(name, n, njoint)
        if p.resample == "global":
            val = np.broadcast_to(draw(p, shape[1:], rng, nominal, integer), shape).copy()
        else:
            val = draw(p, shape, rng, nominal, integer)
        out[name] = val.astype(np.int64) if integer else val
    return out


def resample(
    cfg: RandomizationConfig,
    params: dict[str, np.ndarray],
    rng: np.random.Generator,
    ids: np.ndarray,
    names: tuple[str, ...],
) -> None:
    """Redraw the named items for envs `ids`, in place; global items for all envs at once."""
    n = len(ids)
    for name in names:
        p = getattr(cfg, name)
        if not p.enabled or n == 0:
            continue
        arr = params[name]
        integer = name == "action_lag"
        nominal = 0.0 if integer else _NOMINAL[name]
        if p.resample == "global":
            arr[:] = draw(p, arr.shape[1:], rng, nominal, integer)
        else:
            arr[ids] = draw(p, (n,) + arr.shape[1:], rng, nominal, integer)


def restitution_to_dampratio(e: np.ndarray) -> np.ndarray:
    """The damping ratio of a linear spring-damper whose bounce has restitution e (e=0: 1)."""
    e = np.clip(np.asarray(e, dtype=np.float64), 1e-6, 0.999)
    log_e = np.log(e)
    zeta = -log_e / np.sqrt(math.pi**2 + log_e**2)
    return np.where(e <= 1e-6, 1.0, zeta)


def restitution_solref(e: np.ndarray, timeconst: np.ndarray) -> np.ndarray:
    """(..., 2) MuJoCo solref (timeconst', dampratio) for restitution e at the stiffness of
    the nominal (timeconst, 1).

    MuJoCo's contact spring has stiffness 1 / (timeconst^2 dampratio^2) and damping
    2 / timeconst: lowering only dampratio would stiffen the contact (natural period below
    the 5 ms step at dampratio < 0.06: bounces faster than the fall, energy from nowhere).
    timeconst' = timeconst / dampratio keeps the natural frequency 1 / timeconst and sets
    the damping ratio alone.
    """
    zeta = restitution_to_dampratio(e)
    timeconst = np.asarray(timeconst, dtype=np.float64)
    return np.stack(np.broadcast_arrays(timeconst / zeta, zeta), axis=-1)


def model_fields(
    nominal: dict[str, np.ndarray],
    params: dict[str, np.ndarray],
    ids: np.ndarray,
    base_body: int,
    kp: np.ndarray,
    kd: np.ndarray,
) -> dict[str, np.ndarray]:
    """Per-env model arrays for envs `ids` from nominal model fields and parameters.

    nominal holds the unexpanded model fields geom_friction (ngeom,3), geom_solref (ngeom,2),
    body_mass (nbody,), body_ipos (nbody,3), gravity (3,).
    """
    n = len(ids)
    out: dict[str, np.ndarray] = {}
    fr = np.broadcast_to(nominal["geom_friction"], (n,) + nominal["geom_friction"].shape).copy()
    mu = params["friction"][ids]
    has = ~np.isnan(mu)
    fr[has, :, 0] = mu[has, None]
    out["geom_friction"] = fr
    sol = np.broadcast_to(nominal["geom_solref"], (n,) + nominal["geom_solref"].shape).copy()
    std = nominal["geom_solref"][:, 0] > 0  # geoms in (timeconst, dampratio) form
    e = params["restitution"][ids][:, None]
    sol[:, std] = restitution_solref(e, nominal["geom_solref"][std, 0][None, :])
    out["geom_solref"] = sol
    mass = np.broadcast_to(nominal["body_mass"], (n,) + nominal["body_mass"].shape).copy()
    mass[:, base_body] += params["added_mass"][ids]
    out["body_mass"] = mass
    ipos = np.broadcast_to(nominal["body_ipos"], (n,) + nominal["body_ipos"].shape).copy()
    ipos[:, base_body] += params["com_offset"][ids]
    out["body_ipos"] = ipos
    strength = params["motor_strength"][ids][:, None]
    gain = np.zeros((n, len(kp), 10))
    bias = np.zeros((n, len(kp), 10))
    gain[:, :, 0] = strength * kp * params["kp_factor"][ids][:, None]
    bias[:, :, 1] = -gain[:, :, 0]
    bias[:, :, 2] = -strength * kd * params["kd_factor"][ids][:, None]
    out["actuator_gainprm"] = gain
    out["actuator_biasprm"] = bias
    out["opt.gravity"] = nominal["gravity"][None, :] + params["gravity_offset"][ids]
    return out
