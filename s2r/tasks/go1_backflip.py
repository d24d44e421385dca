"""Go1 back-flip: the paper's Table I (stand -> sit -> jump -> air -> land)."""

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
    rear_feet_off,
    spin,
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


def joint_costs(qd_max: float = 20.0, tau_max: float = 33.5) -> tuple[CostTerm, ...]:
    """The three joint-limit costs every task of the paper shares (d 0.025 each)."""
    return (
        CostTerm("joint_position", {s: joint_pos_violation() for s in STAGES}, 0.025),
        CostTerm("joint_velocity", {s: joint_vel_violation(qd_max) for s in STAGES}, 0.025),
        CostTerm("joint_torque", {s: torque_violation(tau_max) for s in STAGES}, 0.025),
    )


TASK = Task(
    name="go1-backflip",
    robot="go1",
    stages=STAGES,
    transitions=(
        Transition("stand", "sit", after_start() & height_at_least(0.3)),
        Transition("sit", "jump", height_at_most(0.25) & feet_down(0.9)),
        Transition("jump", "air", feet_up(0.1)),
        Transition("air", "land", half_turned(HALF_TURN) & any_foot_down()),
    ),
    rewards=(
        RewardTerm(
            "height",
            {
                "stand": height_near(0.35),
                "sit": height_near(0.2),
                "jump": height_capped(0.5),
                "air": height_capped(0.5),
                "land": height_near(0.35),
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
        RewardTerm("energy", {s: energy() for s in STAGES}),
        RewardTerm("style", {s: style() for s in STAGES}),
    ),
    costs=(
        CostTerm("foot_contact", {"jump": rear_feet_off((2, 3))}, 0.25),
        CostTerm(
            "body_contact",
            {s: link_contact(("base", "hip", "thigh", "calf")) for s in STAGES},
            0.025,
        ),
        *joint_costs(),
    ),
    episode_s=10.0,
    fail=link_contact(("base", "hip"))
    | (in_stages(STAGES, ("air",)) & any_foot_down() & ~half_turned(HALF_TURN)),
    success=turned(1.75 * np.pi) & upright_within(0.8) & feet_down(0.75),
    command="trigger",
    turn_axis=1,
    turn_sign=-1.0,
    turn_stages=("jump", "air", "land"),
    half_turn_when=HALF_TURN,
    trigger_stage="sit",
    description="back-flip: sit, jump off the rear legs, turn backwards about body y, land",
).validate()
