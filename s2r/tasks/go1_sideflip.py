"""Go1 side-flip: the back-flip's stages, rotating to the right about body x (+w_x)."""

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
    link_contact,
    rear_feet_off,
    spin,
    still,
    style,
    turned,
    upright,
    upright_within,
)  # fmt: skip
from .go1_backflip import STAGES, STILL, joint_costs

HALF_TURN = half_turn(axis_fwd=1)  # y_B and z_B both below horizontal

TASK = Task(
    name="go1-sideflip",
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
                "jump": axis_horizontal(0),
                "air": axis_horizontal(0),
            },
        ),
        RewardTerm(
            "velocity", {**{s: still() for s in STILL}, "jump": spin(0, 1.0), "air": spin(0, 1.0)}
        ),
        RewardTerm("energy", {s: energy() for s in STAGES}),
        RewardTerm("style", {s: style() for s in STAGES}),
    ),
    costs=(
        # rolling right, the left feet (FL 1, RL 3) push last: they must not leave first
        CostTerm("foot_contact", {"jump": rear_feet_off((1, 3))}, 0.25),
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
    turn_axis=0,
    turn_sign=1.0,
    turn_stages=("jump", "air", "land"),
    half_turn_when=HALF_TURN,
    trigger_stage="sit",
    description="side-flip: jump off the left legs and turn right about body x, land",
).validate()
