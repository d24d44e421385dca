"""Go1 side-roll: stand -> sit -> half-roll -> full-roll -> recover, rolling about body x."""

import numpy as np

from .base import (
    CostTerm,
    Expr,
    RewardTerm,
    Task,
    Transition,
    after_start,
    energy,
    feet_down,
    height_at_least,
    height_at_most,
    height_near,
    in_stages,
    joint_pos_violation,
    joint_vel_violation,
    link_contact,
    spin,
    still,
    style,
    torque_violation,
    turn_progress,
    turned,
    upright,
    upright_within,
    upside_down,
)  # fmt: skip

STAGES = ("stand", "sit", "half_roll", "full_roll", "recover")
ROLL = ("half_roll", "full_roll")
TASK = Task(
    name="go1-sideroll",
    robot="go1",
    stages=STAGES,
    transitions=(
        Transition("stand", "sit", after_start() & height_at_least(0.3)),
        Transition("sit", "half_roll", height_at_most(0.15)),
        Transition("half_roll", "full_roll", upside_down()),
        Transition("full_roll", "recover", turned(2 * np.pi)),
    ),
    rewards=(
        RewardTerm(
            "height",
            {"stand": height_near(0.35), "sit": height_near(0.12), "recover": height_near(0.35)},
        ),
        RewardTerm(
            "rotation",
            {
                "stand": upright(),
                "sit": upright(),
                **{s: turn_progress(2 * np.pi) for s in ROLL},
                "recover": upright(),
            },
        ),
        RewardTerm(
            "angular_velocity",
            {
                "stand": still(),
                "sit": still(),
                **{s: spin(0, 1.0) for s in ROLL},
                "recover": still(),
            },
        ),
        RewardTerm("energy", {s: energy() for s in STAGES}, preference=0.1),
        RewardTerm("style", {s: style() for s in STAGES}),
    ),
    costs=(
        CostTerm(
            "body_contact", {s: link_contact(("base", "hip")) for s in ("stand", "recover")}, 0.025
        ),
        CostTerm("joint_position", {s: joint_pos_violation() for s in STAGES}, 0.025),
        CostTerm("joint_velocity", {s: joint_vel_violation(20.0) for s in STAGES}, 0.025),
        CostTerm("joint_torque", {s: torque_violation(33.5) for s in STAGES}, 0.025),
    ),
    episode_s=20.0,
    fail=in_stages(STAGES, ("recover",)) & Expr("z_B.z < 0.5", lambda s: s.rot[:, 2, 2] < 0.5)
    | (in_stages(STAGES, ("stand",)) & link_contact(("base",))),
    success=turned(1.9 * np.pi) & upright_within(0.8) & feet_down(0.75),
    turn_axis=0,
    turn_sign=1.0,
    turn_stages=ROLL + ("recover",),
    trigger_stage="sit",
    description="side-roll: lie down, roll a full turn over the back about body x, stand up",
).validate()
