"""The student observation on the robot, built exactly as the simulator builds it (s2r.env).

A frame is [projected_gravity(3), q - q_default, dq, last_action (clipped raw output of the
previous policy step), command]; the observation stacks `history` frames newest first, and a
fresh start fills the history with copies of the first frame. The layout is checked against
the policy contract, so a policy built for another observation is refused.
"""

from __future__ import annotations

import numpy as np

from s2r.contract import ContractError, PolicyContract

FRAME_PARTS = ("projected_gravity", "joint_pos", "joint_vel", "last_action", "command")
ACTION_CLIP = 10.0  # as EnvConfig.action_clip of the simulator
TRIGGER_WINDOW = 0.2  # s: the second slot of the back-flip trigger one-hot


def projected_gravity(quat: np.ndarray) -> np.ndarray:
    """World -z in the body frame, -R^T e_z, for a w x y z body-to-world quaternion."""
    q = np.asarray(quat, dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return -np.array([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)])


def trigger_command(t_since_trigger: float | None) -> np.ndarray:
    """[not triggered, within 0.2 s of the trigger, after], as s2r.env.trigger_command:
    within for 0 <= t < 0.2, after for t >= 0.2; None (or negative) = not triggered yet."""
    t = -1.0 if t_since_trigger is None else t_since_trigger
    within, after = 0.0 <= t < TRIGGER_WINDOW, t >= TRIGGER_WINDOW
    return np.array([not (within or after), within, after], dtype=np.float64)


def velocity_command(sticks: np.ndarray) -> np.ndarray:
    """[vx, vy, wz] from the remote sticks (ly, lx, rx), zero below a norm of 0.5 as in training."""
    lx, rx, _, _, ly = (float(v) for v in sticks)
    cmd = np.array([2.0 * ly, -1.0 * lx, -2.0 * rx])
    return cmd if np.linalg.norm(cmd) >= 0.5 else np.zeros(3)


def expected_layouts(num_joints: int, history: int) -> tuple[list, list]:
    sizes = (3, num_joints, num_joints, num_joints, 3)
    frame = list(zip(FRAME_PARTS, sizes, strict=True))
    obs = [(f"{n}[t-{k}]", s) for k in range(history) for n, s in frame]
    return frame, obs


class ObservationBuilder:
    """Frames and the stacked history for one policy contract."""

    def __init__(self, contract: PolicyContract):
        self.c = contract
        J = contract.action_dim
        frame, obs = expected_layouts(J, contract.history)
        got_frame = [(str(n), int(s)) for n, s in contract.frame_layout]
        got_obs = [(str(n), int(s)) for n, s in contract.obs_layout]
        if got_frame != frame:
            raise ContractError(f"frame layout {got_frame} is not the deploy frame {frame}")
        if got_obs != obs or contract.obs_dim != sum(s for _, s in obs):
            raise ContractError(
                "observation layout is not the student's stacked history "
                f"({contract.history} frames, newest first); teacher policies cannot be deployed"
            )
        self.q0 = np.asarray(contract.default_q, dtype=np.float64)
        self.frame_dim = sum(s for _, s in frame)
        self.hist = np.zeros((contract.history, self.frame_dim))
        self.fresh = True

    def reset(self) -> None:
        self.fresh = True

    def frame(
        self, quat: np.ndarray, q: np.ndarray, dq: np.ndarray, last_action: np.ndarray,
        command: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        return np.concatenate([projected_gravity(quat), q - self.q0, dq, last_action, command])

    def push(self, frame: np.ndarray) -> np.ndarray:
        """Add the newest frame; returns the float32 observation (newest first)."""
        if self.fresh:
            self.hist[:] = frame
            self.fresh = False
        else:
            self.hist[1:] = self.hist[:-1]
            self.hist[0] = frame
        return self.hist.reshape(-1).astype(np.float32)
