"""Go1 two-hand walk: stand -> tilt -> walk on the front legs, nose down about 45 degrees."""

import numpy as np

from .base import (
    CostTerm,
    RewardTerm,
    Task,
    Transition,
    energy,
    feet_down,
    feet_off,
    height_near,
    joint_pos_violation,
    joint_vel_violation,
    link_contact,
    pitch_near,
    stage_time_over,
    still,
    style,
    time_over,
    torque_violation,
    track_velocity,
    upright,
    upright_within,
)  # fmt: skip
from .base import after_start as _after_start

STAGES = ("stand", "tilt", "walk")
NOSE_DOWN = np.pi / 4

TASK = Task(
    name="go1-twohand",
    robot="go1",
    stages=STAGES,
    transitions=(
        Transition("stand", "tilt", _after_start() & ~time_over(15.0)),
        Transition("tilt", "walk", stage_time_over(5.0)),
        Transition("walk", "stand", time_over(15.0)),
    ),
    rewards=(
        RewardTerm(
            "height",
            {"stand": height_near(0.35), "tilt": height_near(0.3), "walk": height_near(0.3)},
        ),
        RewardTerm(
            "balance",
            {"stand": upright(), "tilt": pitch_near(NOSE_DOWN), "walk": pitch_near(NOSE_DOWN)},
        ),
        RewardTerm("velocity", {"stand": still(), "tilt": still(), "walk": track_velocity()}),
        RewardTerm("energy", {s: energy() for s in STAGES}),
        RewardTerm("style", {s: style() for s in STAGES}),
    ),
    costs=(
        CostTerm("rear_foot_contact", {"walk": feet_off((2, 3), "mean(rear foot contact)")}, 0.025),
        CostTerm(
            "body_contact",
            {s: link_contact(("base", "hip", "thigh", "calf")) for s in STAGES},
            0.025,
        ),
        CostTerm("joint_position", {s: joint_pos_violation() for s in STAGES}, 0.025),
        CostTerm("joint_velocity", {s: joint_vel_violation(20.0) for s in STAGES}, 0.025),
        CostTerm("joint_torque", {s: torque_violation(33.5) for s in STAGES}, 0.025),
    ),
    episode_s=20.0,
    fail=link_contact(("base", "hip")),
    success=upright_within(0.8) & feet_down(0.75),
    command="velocity",
    turn_stages=(),
    description="two-hand walk: tip onto the front legs, rear legs up, track a velocity command",
).validate()
