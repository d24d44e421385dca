"""Every transition rule, fail condition and reward/cost term of the six tasks, on hand-built
states (conftest.make_state); the env-level checks of the same rules are in test_env_*.py."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rot_x, rot_y

from s2r.tasks import get_task
from s2r.tasks.base import CostTerm, Expr, Task, Transition, evaluate_stagewise

BACKFLIP = get_task("go1-backflip")
SIDEFLIP = get_task("go1-sideflip")
SIDEROLL = get_task("go1-sideroll")
TWOHAND = get_task("go1-twohand")
H1FLIP = get_task("h1-backflip")
H1HAND = get_task("h1-twohand")


def advance(task: Task, stage: str, s) -> list[str]:
    """The stage names after one step's transitions from `stage` (s.stage is set to it)."""
    s.stage = np.full(len(s.height), task.stage_index(stage))
    new, moved = task.advance(s.stage, s)
    assert (moved == (new != s.stage)).all()
    return [task.stages[i] for i in new]


def rewards(task, stage, s) -> dict[str, np.ndarray]:
    st = np.full(len(s.height), task.stage_index(stage))
    vals = evaluate_stagewise(task.rewards, st, s, task.stages, lambda t: 0.0)
    return {r.name: vals[:, k] for k, r in enumerate(task.rewards)}


def costs(task, stage, s) -> dict[str, np.ndarray]:
    st = np.full(len(s.height), task.stage_index(stage))
    vals = evaluate_stagewise(task.costs, st, s, task.stages, lambda t: t.threshold)
    return {c.name: vals[:, k] for k, c in enumerate(task.costs)}


def fails(task, stage, s) -> np.ndarray:
    s.stage = np.full(len(s.height), task.stage_index(stage))
    return task.fail(s) > 0


# ------------------------------------------------------------------ go1 back-flip / side-flip
@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP])
def test_flip_stand_to_sit_after_start_time_when_tall(task, make_state):
    s = make_state(task, 4, t=[1.0, 1.0, 0.4, 1.0], start_time=0.5, height=[0.30, 0.35, 0.35, 0.29])
    assert advance(task, "stand", s) == ["sit", "sit", "stand", "stand"]


@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP])
def test_flip_sit_to_jump_low_with_feet_down(task, make_state):
    feet = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 0]], dtype=bool)
    s = make_state(task, 3, height=[0.25, 0.26, 0.2], foot_contact=feet)
    assert advance(task, "sit", s) == ["jump", "sit", "sit"]  # 3 of 4 feet < 0.9


@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP])
def test_flip_jump_to_air_when_all_feet_off(task, make_state):
    feet = np.array([[0, 0, 0, 0], [0, 0, 1, 0]], dtype=bool)
    s = make_state(task, 2, foot_contact=feet, height=0.4)
    assert advance(task, "jump", s) == ["air", "jump"]


@pytest.mark.parametrize(
    ("task", "half_turn_rot"),
    [
        (BACKFLIP, rot_y(-1.25 * np.pi)),  # pitched backwards by 225 degrees
        (SIDEFLIP, rot_x(1.25 * np.pi)),  # rolled right by 225 degrees
    ],
)
def test_flip_half_turn_orientation(task, half_turn_rot, make_state):
    """The half-turn condition: the forward (x, side-flip y) and up axes below horizontal."""
    angles = [0.5, 0.9, 1.1, 1.25, 1.45, 1.6, 1.9]
    sign = -1 if task is BACKFLIP else 1
    rots = [
        rot_y(sign * a * np.pi) if task is BACKFLIP else rot_x(sign * a * np.pi) for a in angles
    ]
    s = make_state(task, len(angles), rot=np.stack(rots))
    held = task.half_turn_when(s) > 0
    assert held.tolist() == [False, False, True, True, True, False, False]
    one = make_state(task, 1, rot=half_turn_rot)
    assert (task.half_turn_when(one) > 0).all()


@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP, H1FLIP])
def test_air_to_land_only_at_first_contact_after_the_half_turn(task, make_state):
    feet_on = np.ones((4, len(make_state(task).foot_contact[0])), dtype=bool)
    feet_on[[0, 2]] = False
    # env: (no contact, no half turn), (contact, no half turn), (no contact, half), (contact, half)
    s = make_state(
        task, 4, foot_contact=feet_on, half_turned=[False, False, True, True], height=1.0
    )
    assert advance(task, "air", s) == ["air", "air", "air", "land"]
    # touching down without the half turn is a fail, with it not
    assert fails(task, "air", s).tolist() == [False, True, False, False]


@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP])
def test_flip_fails_on_base_or_hip_contact_in_any_stage(task, make_state):
    for stage in task.stages:
        s = make_state(
            task,
            4,
            link_contact={
                "base": [1, 0, 0, 0],
                "hip": [0, 1, 0, 0],
                "thigh": [0, 0, 1, 0],
                "calf": [0, 0, 0, 0],
            },
            half_turned=True,
        )
        assert fails(task, stage, s).tolist() == [True, True, False, False], stage


def test_backflip_rear_feet_off_before_front_charges_foot_contact(make_state):
    # FR FL RR RL: rear off / front down, one rear off, all down, front off / rear down
    feet = np.array([[1, 1, 0, 0], [1, 1, 1, 0], [1, 1, 1, 1], [0, 0, 1, 1]], dtype=bool)
    s = make_state(BACKFLIP, 4, foot_contact=feet)
    c = costs(BACKFLIP, "jump", s)["foot_contact"]
    np.testing.assert_allclose(c, [1.0, 0.5, 0.0, 0.0])
    assert (c[:2] > 0.25).all()  # above the threshold d
    # the side-flip jumps off the left feet (FL 1, RL 3): right feet may leave first
    feet = np.array([[1, 0, 1, 0], [0, 1, 0, 1]], dtype=bool)
    np.testing.assert_allclose(
        costs(SIDEFLIP, "jump", make_state(SIDEFLIP, 2, foot_contact=feet))["foot_contact"],
        [1.0, 0.0],
    )


@pytest.mark.parametrize("task", [BACKFLIP, SIDEFLIP, SIDEROLL, TWOHAND, H1FLIP, H1HAND])
def test_cost_undefined_in_a_stage_outputs_its_threshold(task, make_state):
    # a state that violates everything: any defined cost would not equal d
    s = make_state(
        task, 1, foot_contact=False, link_contact={g: True for g in make_state(task).link_contact}
    )
    for stage in task.stages:
        got = costs(task, stage, s)
        for c in task.costs:
            if stage not in c.per_stage:
                assert got[c.name][0] == c.threshold, (task.name, stage, c.name)
    # and an undefined reward is 0
    for stage in task.stages:
        got = rewards(task, stage, s)
        for r in task.rewards:
            if stage not in r.per_stage:
                assert got[r.name][0] == 0.0


def test_backflip_reward_terms_per_stage(make_state):
    s = make_state(
        BACKFLIP,
        2,
        height=[0.3, 0.6],
        lin_vel=[[1.0, 2.0, 0.0]] * 2,
        ang_vel=[[0.0, -3.0, 0.5]] * 2,
        turn=[1.0, 7.0],
    )
    r = rewards(BACKFLIP, "stand", s)
    np.testing.assert_allclose(r["height"], [-0.05, -0.25])
    np.testing.assert_allclose(r["velocity"], -(1 + 4 + 0.25))
    np.testing.assert_allclose(r["balance"], 0.0, atol=1e-12)
    np.testing.assert_allclose(rewards(BACKFLIP, "sit", s)["height"], [-0.1, -0.4])
    r = rewards(BACKFLIP, "jump", s)
    np.testing.assert_allclose(r["height"], [0.3, 0.0])  # 1[p_z <= 0.5] p_z
    # -w_y until one full turn (turn 7 > 2 pi gets nothing)
    np.testing.assert_allclose(r["velocity"], [3.0, 0.0])
    # balance in the air: y_B horizontal; upright has y_B horizontal -> 0
    np.testing.assert_allclose(r["balance"], 0.0, atol=1e-12)
    tilted = make_state(BACKFLIP, 1, rot=rot_x(0.3))  # y_B tilted up 0.3 rad
    np.testing.assert_allclose(rewards(BACKFLIP, "air", tilted)["balance"], -0.3)
    np.testing.assert_allclose(rewards(BACKFLIP, "land", tilted)["balance"], -0.3)
    tau = np.zeros((1, 12))
    tau[0, :2] = 6.0
    q = BACKFLIP_Q0 + 0.0
    q[0] += 0.6
    r = rewards(BACKFLIP, "air", make_state(BACKFLIP, 1, tau=tau, q=q))
    np.testing.assert_allclose(r["energy"], -72 / 12)
    np.testing.assert_allclose(r["style"], -0.36 / 12)


BACKFLIP_Q0 = np.array([-0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5])


def test_joint_limit_costs_are_fractions_of_joints(make_state):
    q = BACKFLIP_Q0.copy()
    q[0] = 0.6  # hip > 0.5
    q[2] = -2.7  # calf < -2.6
    qd = np.zeros(12)
    qd[:3] = 25.0
    tau = np.zeros(12)
    tau[5] = -40.0
    s = make_state(BACKFLIP, 1, q=q, qd=qd, tau=tau)
    for stage in BACKFLIP.stages:
        c = costs(BACKFLIP, stage, s)
        np.testing.assert_allclose(
            [c["joint_position"][0], c["joint_velocity"][0], c["joint_torque"][0]],
            [2 / 12, 3 / 12, 1 / 12],
        )


def test_body_contact_cost_counts_base_hip_thigh_calf(make_state):
    for group in ("base", "hip", "thigh", "calf"):
        s = make_state(BACKFLIP, 1, link_contact={group: True})
        for stage in BACKFLIP.stages:
            assert costs(BACKFLIP, stage, s)["body_contact"][0] == 1.0
    assert costs(BACKFLIP, "stand", make_state(BACKFLIP))["body_contact"][0] == 0.0


def test_flip_success_needs_the_turn_upright_and_feet(make_state):
    s = make_state(
        BACKFLIP,
        4,
        turn=[5.6, 5.4, 5.6, 5.6],
        rot=np.stack([np.eye(3), np.eye(3), rot_y(0.8), np.eye(3)]),
        foot_contact=np.array([[1] * 4, [1] * 4, [1] * 4, [1, 1, 0, 0]], dtype=bool),
    )
    assert (BACKFLIP.success(s) > 0).tolist() == [True, False, False, False]


# ------------------------------------------------------------------ go1 side-roll
def test_sideroll_transitions(make_state):
    s = make_state(SIDEROLL, 2, t=1.0, start_time=0.5, height=[0.3, 0.29])
    assert advance(SIDEROLL, "stand", s) == ["sit", "stand"]
    s = make_state(SIDEROLL, 2, height=[0.15, 0.16])
    assert advance(SIDEROLL, "sit", s) == ["half_roll", "sit"]
    s = make_state(SIDEROLL, 2, rot=np.stack([rot_x(0.55 * np.pi), rot_x(0.45 * np.pi)]))
    assert advance(SIDEROLL, "half_roll", s) == ["full_roll", "half_roll"]
    s = make_state(SIDEROLL, 2, turn=[2 * np.pi, 2 * np.pi - 0.01])
    assert advance(SIDEROLL, "full_roll", s) == ["recover", "full_roll"]
    assert advance(SIDEROLL, "recover", s) == ["recover", "recover"]


def test_sideroll_fails(make_state):
    s = make_state(SIDEROLL, 3, rot=np.stack([rot_x(1.1), rot_x(1.0), np.eye(3)]))
    # recover: z_B.z < 0.5 (cos 1.1 = 0.45) fails
    assert fails(SIDEROLL, "recover", s).tolist() == [True, False, False]
    assert not fails(SIDEROLL, "full_roll", s).any()  # lying on the side is the task
    s = make_state(SIDEROLL, 1, link_contact={"base": True})
    assert fails(SIDEROLL, "stand", s).all()
    assert not fails(SIDEROLL, "half_roll", s).any()  # rolling over the back touches it


def test_sideroll_rewards(make_state):
    s = make_state(SIDEROLL, 2, turn=[np.pi, 8.0], ang_vel=[[2.0, 0, 0]] * 2)
    r = rewards(SIDEROLL, "half_roll", s)
    np.testing.assert_allclose(r["rotation"], [0.5, 1.0])
    np.testing.assert_allclose(r["angular_velocity"], [2.0, 0.0])  # +w_x until a full turn
    assert [t.preference for t in SIDEROLL.rewards if t.name == "energy"] == [0.1]
    np.testing.assert_allclose(
        rewards(SIDEROLL, "sit", make_state(SIDEROLL, 1, height=0.2))["height"], -0.08
    )


# ------------------------------------------------------------------ go1 two-hand walk
def test_twohand_timed_transitions(make_state):
    s = make_state(TWOHAND, 3, t=[2.0, 2.0, 19.0], start_time=[1.0, 3.0, 1.0])
    assert advance(TWOHAND, "stand", s) == ["tilt", "stand", "stand"]  # not after 15 s
    s = make_state(TWOHAND, 2, stage_time=[5.02, 4.98])
    assert advance(TWOHAND, "tilt", s) == ["walk", "tilt"]
    s = make_state(TWOHAND, 2, t=[16.1, 15.9], start_time=1.0)
    assert advance(TWOHAND, "walk", s) == ["stand", "walk"]


def test_twohand_costs_and_tracking(make_state):
    feet = np.array([[1, 1, 1, 0], [1, 1, 0, 0]], dtype=bool)
    cmd = np.array([[1.0, 0.5, -1.0]] * 2)
    s = make_state(
        TWOHAND,
        2,
        foot_contact=feet,
        command=cmd,
        lin_vel=[[1.0, 0.0, 0.0]] * 2,
        ang_vel=[[0.0, 0.0, 0.0]] * 2,
    )
    np.testing.assert_allclose(costs(TWOHAND, "walk", s)["rear_foot_contact"], [0.5, 0.0])
    assert (costs(TWOHAND, "stand", s)["rear_foot_contact"] == 0.025).all()
    np.testing.assert_allclose(rewards(TWOHAND, "walk", s)["velocity"], -(0.25 + 1.0))
    nose = make_state(TWOHAND, 1, rot=rot_y(np.pi / 4))  # nose 45 degrees down
    np.testing.assert_allclose(rewards(TWOHAND, "walk", nose)["balance"], 0.0, atol=1e-9)
    assert (fails(TWOHAND, "walk", make_state(TWOHAND, 1, link_contact={"hip": True}))).all()


# ------------------------------------------------------------------ H1 back-flip
def test_h1_backflip_transitions(make_state):
    s = make_state(H1FLIP, 3, t=1.0, start_time=0.5, height=0.95, turn=[0.0, 3.5, 0.0])
    s.height[2] = 0.85
    assert advance(H1FLIP, "stand", s) == ["sit", "stand", "stand"]  # not again after a flip
    feet = np.array([[1, 1], [1, 0]], dtype=bool)
    s = make_state(H1FLIP, 2, height=0.7, foot_contact=feet)
    assert advance(H1FLIP, "sit", s) == ["jump", "sit"]  # both feet down
    feet = np.array([[0, 0], [0, 1], [0, 0]], dtype=bool)
    s = make_state(H1FLIP, 3, height=[0.8, 0.9, 0.79], foot_contact=feet)
    assert advance(H1FLIP, "jump", s) == ["air", "jump", "jump"]
    s = make_state(H1FLIP, 2, stage_time=[0.22, 0.18])
    assert advance(H1FLIP, "land", s) == ["stand", "land"]  # back to stand 0.2 s after landing
    assert [r.preference for r in H1FLIP.rewards] == [1, 1, 1, 0.1, 0.1]


def test_h1_backflip_fails_on_base_contact_only(make_state):
    s = make_state(H1FLIP, 3, link_contact={"base": [1, 0, 0], "leg": [0, 1, 0], "hand": [0, 0, 1]})
    assert fails(H1FLIP, "stand", s).tolist() == [True, False, False]
    assert costs(H1FLIP, "stand", s)["body_contact"].tolist() == [1.0, 1.0, 1.0]


# ------------------------------------------------------------------ H1 two-hand walk
def test_h1_twohand_transitions_and_gait(make_state):
    s = make_state(H1HAND, 2, t=1.0, start_time=[0.5, 1.5])
    assert advance(H1HAND, "stand", s) == ["tilt", "stand"]
    s = make_state(
        H1HAND,
        3,
        rot=np.stack([rot_y(np.pi), rot_y(np.pi), rot_y(0.4 * np.pi)]),
        stage_time=[0.6, 0.4, 0.6],
    )
    assert advance(H1HAND, "tilt", s) == ["walk", "tilt", "tilt"]
    # 3 Hz alternating hands: first 1/6 s left down/right up, next 1/6 s the other way
    hands = np.array([[0, 1], [1, 0], [1, 0], [1, 1]], dtype=bool)
    s = make_state(
        H1HAND,
        4,
        stage_time=[0.05, 0.05, 0.2, 0.2],
        link_each={"hand": hands},
        foot_contact=np.zeros((4, 2), dtype=bool),
    )
    np.testing.assert_allclose(costs(H1HAND, "walk", s)["gait"], [0.0, 1.0, 0.0, 0.5])
    np.testing.assert_allclose(costs(H1HAND, "walk", s)["foot_contact"], 0.0)
    assert (costs(H1HAND, "stand", s)["gait"] == 0.25).all()
    assert (
        H1HAND.success(
            make_state(H1HAND, 1, rot=rot_y(np.pi), foot_contact=np.zeros((1, 2), dtype=bool))
        )
        > 0
    ).all()


# ------------------------------------------------------------------ the rule machinery
def test_at_most_one_advance_per_step(make_state):
    """Rules that would chain (every condition true) advance one stage per step."""
    always = Expr("true", lambda s: np.ones(len(s.height), dtype=bool))
    task = Task(
        name="chain",
        robot="go1",
        stages=("a", "b", "c", "d"),
        transitions=(
            Transition("a", "b", always),
            Transition("b", "c", always),
            Transition("c", "d", always),
        ),
        rewards=(),
        costs=(CostTerm("x", {}, 0.5),),
        episode_s=1.0,
        fail=~always,
        success=always,
    ).validate()
    s = make_state(task, 2)
    stage = np.array([0, 1])
    seen = [stage.tolist()]
    for _ in range(3):
        stage, moved = task.advance(stage, s)
        seen.append(stage.tolist())
    assert seen == [[0, 1], [1, 2], [2, 3], [3, 3]]
    # the same through a real task: stand -> tilt and tilt -> walk both hold
    s = make_state(TWOHAND, 1, t=2.0, start_time=1.0, stage_time=6.0)
    assert advance(TWOHAND, "stand", s) == ["tilt"]


def test_task_validation_refuses_unknown_stages():
    bad = Task(
        name="bad",
        robot="go1",
        stages=("a",),
        transitions=(Transition("a", "zzz", Expr("t", lambda s: s.t > 0)),),
        rewards=(),
        costs=(),
        episode_s=1.0,
        fail=Expr("f", lambda s: s.t < 0),
        success=Expr("s", lambda s: s.t > 0),
    )
    with pytest.raises(ValueError, match="unknown stage 'zzz'"):
        bad.validate()
