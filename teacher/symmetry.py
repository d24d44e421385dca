"""Left/right mirror of the Go1's observations and actions, for the optional symmetry loss.

SPEC §3 lists a left/right symmetry term as optional. For a task that is symmetric about the
body's sagittal plane (the back-flip, two-hand walk), the mirrored state's action should be
the mirrored action: loss = mean (mu(M_s s) - M_a mu(s))^2. Legs are FR, FL, RR, RL, each
(hip, thigh, calf): the mirror swaps left and right legs and negates hip abduction; vectors
in the body frame negate y, angular velocity (a pseudo-vector) negates x and z.
"""

from __future__ import annotations

import numpy as np
import torch

LEG_SWAP = np.array([1, 0, 3, 2])  # FR <-> FL, RR <-> RL


def _joints(offset: int) -> tuple[np.ndarray, np.ndarray]:
    perm = np.concatenate([3 * leg + np.arange(3) for leg in LEG_SWAP]) + offset
    sign = np.tile([-1.0, 1.0, 1.0], 4)
    return perm, sign


# how each named part of the observation mirrors: (index permutation, sign) of a part of size n
_VECTOR = (np.arange(3), np.array([1.0, -1.0, 1.0]))
_PSEUDO = (np.arange(3), np.array([-1.0, 1.0, -1.0]))
_PARTS = {
    "projected_gravity": lambda n: _VECTOR,
    "lin_vel": lambda n: _VECTOR,
    "ang_vel": lambda n: _PSEUDO,
    "joint_pos": lambda n: _joints(0),
    "joint_vel": lambda n: _joints(0),
    "last_action": lambda n: _joints(0),
    "foot_contact": lambda n: (LEG_SWAP, np.ones(4)),
}
_UNCHANGED = ("command", "height", "friction", "restitution", "stage_onehot")


class Mirror:
    """Index permutations and signs that mirror an observation (by its layout) and an action."""

    def __init__(self, layout: list[tuple[str, int]], act_dim: int):
        if act_dim != 12:
            raise ValueError(f"the mirror is defined for the Go1's 12 joints, not {act_dim}")
        perm, sign, start = [], [], 0
        for name, size in layout:
            base = name.split("[")[0]
            if base in _PARTS:
                p, s = _PARTS[base](size)
                if len(p) != size:
                    raise ValueError(f"cannot mirror {name} of size {size}")
            elif base in _UNCHANGED:
                p, s = np.arange(size), np.ones(size)
            else:
                raise ValueError(f"no mirror rule for observation part {name!r}")
            perm.append(p + start)
            sign.append(s)
            start += size
        self.obs_perm = torch.as_tensor(np.concatenate(perm), dtype=torch.long)
        self.obs_sign = torch.as_tensor(np.concatenate(sign), dtype=torch.float32)
        ap, asg = _joints(0)
        self.act_perm = torch.as_tensor(ap, dtype=torch.long)
        self.act_sign = torch.as_tensor(asg, dtype=torch.float32)

    def obs(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., self.obs_perm] * self.obs_sign

    def act(self, a: torch.Tensor) -> torch.Tensor:
        return a[..., self.act_perm] * self.act_sign
