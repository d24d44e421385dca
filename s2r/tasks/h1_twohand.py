"""H1 two-hand walk: stand -> tilt -> walk upside down on the hands with a 3 Hz gait."""

from .base import (
    CostTerm,
    RewardTerm,
    Task,
    Transition,
    after_start,
    energy,
    feet_off,
    gait_mismatch,
    height_near,
    inverted,
    joint_pos_violation,
    joint_vel_violation,
    link_contact,
    stage_time_over,
    still,
    style,
    torque_violation,
    track_velocity,
    upright,
    upside_down,
)  # fmt: skip

STAGES = ("stand", "tilt", "walk")

TASK = Task(
    name="h1-twohand",
    robot="h1",
    stages=STAGES,
    transitions=(
        Transition("stand", "tilt", after_start()),
        Transition("tilt", "walk", upside_down() & stage_time_over(0.5)),
    ),
    rewards=(
        RewardTerm(
            "height",
            {"stand": height_near(0.95), "tilt": height_near(0.7), "walk": height_near(0.7)},
        ),
        RewardTerm("balance", {"stand": upright(), "tilt": inverted(), "walk": inverted()}),
        RewardTerm("velocity", {"stand": still(), "tilt": still(), "walk": track_velocity()}),
        RewardTerm("energy", {s: energy() for s in STAGES}, preference=0.1),
        RewardTerm("style", {s: style() for s in STAGES}, preference=0.1),
    ),
    costs=(
        CostTerm("foot_contact", {"walk": feet_off((0, 1), "mean(foot contact)")}, 0.025),
        CostTerm("gait", {"walk": gait_mismatch("hand", 3.0)}, 0.25),
        CostTerm("body_contact", {s: link_contact(("base", "leg")) for s in STAGES}, 0.025),
        CostTerm("joint_position", {s: joint_pos_violation() for s in STAGES}, 0.025),
        CostTerm("joint_velocity", {s: joint_vel_violation(30.0) for s in STAGES}, 0.025),
        CostTerm("joint_torque", {s: torque_violation(300.0) for s in STAGES}, 0.025),
    ),
    episode_s=10.0,
    fail=link_contact(("base",)),
    success=upside_down() & feet_off((0, 1), "no foot contact").__invert__(),
    command="velocity",
    description="humanoid two-hand walk: go onto the hands, walk upside down, 3 Hz hand gait",
).validate()
