"""H1 back-flip: the five flip stages at humanoid heights; back to stand after landing."""

import numpy as np

from .base import (
    CostTerm,
    RewardTerm,
    Task,
    Transition,
    after_start,
    any_foot_down,
    axis_horizontal,
    energy,
    feet_down,
    feet_up,
    half_turn,
    half_turned,
    height_at_least,
    height_at_most,
    height_capped,
    height_near,
    in_stages,
    joint_pos_violation,
    joint_vel_violation,
    link_contact,
    spin,
    stage_time_over,
    still,
    style,
    torque_violation,
    turned,
    upright,
    upright_within,
)  # fmt: skip

STAGES = ("stand", "sit", "jump", "air", "land")
STILL = ("stand", "sit", "land")
HALF_TURN = half_turn()  # x_B and z_B both below horizontal

TASK = Task(
    name="h1-backflip",
    robot="h1",
    stages=STAGES,
    transitions=(
        Transition(
            "stand", "sit", after_start() & height_at_least(0.9) & ~turned(np.pi)
        ),  # once: not again after the flip
        Transition("sit", "jump", height_at_most(0.7) & feet_down(1.0)),
        Transition("jump", "air", feet_up(0.5) & height_at_least(0.8)),
        Transition("air", "land", half_turned(HALF_TURN) & any_foot_down()),
        Transition("land", "stand", stage_time_over(0.2)),
    ),
    rewards=(
        RewardTerm(
            "height",
            {
                "stand": height_near(0.95),
                "sit": height_near(0.6),
                "jump": height_capped(1.5),
                "air": height_capped(1.5),
                "land": height_near(0.95),
            },
        ),
        RewardTerm(
            "balance",
            {
                **{s: upright() for s in STILL},
                "jump": axis_horizontal(1),
                "air": axis_horizontal(1),
            },
        ),
        RewardTerm(
            "velocity", {**{s: still() for s in STILL}, "jump": spin(1, -1.0), "air": spin(1, -1.0)}
        ),
        RewardTerm("energy", {s: energy() for s in STAGES}, preference=0.1),
        RewardTerm("style", {s: style() for s in STAGES}, preference=0.1),
    ),
    costs=(
        CostTerm("body_contact", {s: link_contact(("base", "leg", "hand")) for s in STAGES}, 0.025),
        CostTerm("joint_position", {s: joint_pos_violation() for s in STAGES}, 0.025),
        CostTerm("joint_velocity", {s: joint_vel_violation(30.0) for s in STAGES}, 0.025),
        CostTerm("joint_torque", {s: torque_violation(300.0) for s in STAGES}, 0.025),
    ),
    episode_s=10.0,
    fail=link_contact(("base",))
    | (in_stages(STAGES, ("air",)) & any_foot_down() & ~half_turned(HALF_TURN)),
    success=turned(1.75 * np.pi) & upright_within(0.8) & feet_down(0.5),
    turn_axis=1,
    turn_sign=-1.0,
    turn_stages=("jump", "air", "land", "stand"),
    half_turn_when=HALF_TURN,
    trigger_stage="sit",
    description="humanoid back-flip: crouch, jump, turn backwards about body y, land, stand",
).validate()
