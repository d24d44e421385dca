"""Open-loop push test: how fast can the Go1 model leave the ground, with and without the
Menagerie's passive joint damping?

    python scripts/push_test.py

From a sit (thigh 1.3, calf -2.4) every leg is commanded well past full extension, so the PD
torques saturate at their limit; prints the peak base v_z and the peak joint speed over 0.1 s.
"""

from __future__ import annotations

import mujoco
import numpy as np

from s2r.robots import GO1, ContactConfig, build_model


def push(damping: float | None) -> tuple[float, float]:
    model = build_model(GO1, ContactConfig(joint_damping=damping))
    data = mujoco.MjData(model)
    q0 = np.array(GO1.default_q)
    sit = q0.copy()
    sit[1::3], sit[2::3] = 1.3, -2.4
    data.qpos[7:], data.qpos[2] = sit, 0.2
    data.ctrl[:] = sit
    for _ in range(400):  # settle into the sit for 2 s
        mujoco.mj_step(model, data)
    ext = q0.copy()
    ext[1::3], ext[2::3] = 0.5, -0.95
    data.ctrl[:] = 2 * ext - sit  # twice the way to full extension: saturated torques
    vz = qd = 0.0
    for _ in range(20):  # 0.1 s
        mujoco.mj_step(model, data)
        vz, qd = max(vz, data.qvel[2]), max(qd, np.abs(data.qvel[6:]).max())
    return vz, qd


if __name__ == "__main__":
    for name, damping in (("menagerie (hip 1, thigh/calf 2)", None), ("none (paper)", 0.0)):
        vz, qd = push(damping)
        print(f"joint damping {name}: peak base v_z {vz:.2f} m/s, peak |qd| {qd:.1f} rad/s")
