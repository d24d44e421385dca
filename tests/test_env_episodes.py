"""StageEnv episodes: stage logic in the simulator, metrics, observations and their layout."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import quat_of, rot_y, zeros

from randomization.config import RandomizationConfig
from s2r.tasks import get_task
from s2r.tasks.base import Expr, Task, Transition

ALWAYS = Expr("true", lambda s: np.ones(len(s.height), dtype=bool))


def place(env, i: int, height: float, rot=np.eye(3)) -> None:
    """Put env i's base at `height` with orientation `rot`, at rest, joints at default."""
    env.engine.qpos[i, 2] = height
    env.engine.qpos[i, 3:7] = quat_of(rot)
    env.engine.qpos[i, env.qadr] = env.q0
    env.engine.qvel[i] = 0.0


def test_upside_down_base_completes_the_half_turn_and_lands(make_env):
    """air -> land fires at the first foot contact, and only after the half turn."""
    env = make_env("go1-backflip", num_envs=2)
    air = env.task.stage_index("air")
    env.stage[:] = air
    place(env, 0, 1.5, rot_y(-1.25 * np.pi))  # 225 degrees into a back-flip, in the air
    place(env, 1, 1.5)  # upright: no half turn
    _, _, _, done, info = env.step(zeros(env))
    assert not done.any() and (env.stage == air).all()
    assert env.half_turned.tolist() == [True, False]
    # both upright just above the floor: they fall onto their feet
    place(env, 0, 0.42)
    place(env, 1, 0.42)
    for _ in range(20):
        contact_before = env.state.foot_contact.any(axis=1)
        _, _, _, done, info = env.step(zeros(env))
        touch = env.state.foot_contact.any(axis=1) if not done.any() else None
        if done.any() or (touch is not None and touch.any()):
            break
        assert (env.stage == air).all() and not contact_before.any()
    assert info["stage_advanced"].tolist() == [True, False]
    assert env.stage[0] == env.task.stage_index("land") and not info["failed"][0]
    assert info["failed"][1] and done[1]  # touching down without the half turn fails
    assert info["episodes"]["failed"].tolist() == [True]


def test_half_turn_is_latched_only_in_turn_stages(make_env):
    env = make_env("go1-backflip", num_envs=2)
    env.stage[:] = [0, env.task.stage_index("jump")]
    for i in range(2):
        place(env, i, 1.5, rot_y(-1.25 * np.pi))
    env.step(zeros(env))
    assert env.half_turned.tolist() == [False, True]


def test_trigger_command_follows_the_sit_stage(make_env):
    env = make_env("go1-backflip", num_envs=2)
    env.start_time[:] = [0.0, 100.0]
    cmds, stages = [], []
    for _ in range(20):
        obs, *_ = env.step(zeros(env))
        cmds.append(env.command.copy())
        stages.append(env.stage.copy())
    cmds, stages = np.array(cmds), np.array(stages)
    # env 1 never triggers
    assert (cmds[:, 1] == [1, 0, 0]).all() and (stages[:, 1] == 0).all()
    # env 0 enters sit once it stands tall enough; then 10 steps (0.2 s) of "within", "after"
    sit = np.flatnonzero(stages[:, 0] == 1)
    if len(sit) == 0:
        pytest.skip("the robot did not reach sit (stand height) in 20 steps")
    k = sit[0]
    assert (cmds[:k, 0] == [1, 0, 0]).all()
    assert (cmds[k : k + 10, 0] == [0, 1, 0]).all()
    assert (cmds[k + 10 :, 0] == [0, 0, 1]).all()
    np.testing.assert_array_equal(obs["student"][0, 39:42], cmds[-1, 0])  # the frame's command


def chain_task(episode_s: float, **kw) -> Task:
    base = dict(
        name="chain",
        robot="go1",
        stages=("a", "b", "c", "d"),
        transitions=tuple(Transition(x, y, ALWAYS) for x, y in ("ab", "bc", "cd")),
        rewards=(),
        costs=(),
        episode_s=episode_s,
        fail=~ALWAYS,
        success=ALWAYS,
    )
    base.update(kw)
    return Task(**base).validate()


def test_env_advances_at_most_one_stage_per_step(make_env):
    from randomization.config import preset_off
    from s2r.env import EnvConfig, StageEnv

    env = StageEnv(EnvConfig(num_envs=2, nthread=1), preset_off(), task=chain_task(10.0))
    seen = []
    for _ in range(5):
        _, _, _, _, info = env.step(zeros(env))
        seen.append((info["stage"][0], env.stage[0], info["stage_advanced"][0]))
    assert seen == [(0, 1, True), (1, 2, True), (2, 3, True), (3, 3, False), (3, 3, False)]


def test_stage_fractions_and_success_only_on_time_outs_without_fail(make_env):
    from randomization.config import preset_off
    from s2r.env import EnvConfig, StageEnv

    # envs with start_time > 2.5 fail in the very last step; the others time out
    late_fail = Expr(
        "last step and start > 2.5", lambda s: (s.t >= 0.2 - 1e-9) & (s.start_time > 2.5)
    )
    task = chain_task(0.2, fail=late_fail)
    env = StageEnv(EnvConfig(num_envs=8, nthread=1, seed=2), preset_off(), task=task)
    start = env.start_time.copy()
    assert (start > 2.5).any() and (start <= 2.5).any()
    for k in range(10):
        _, _, _, done, info = env.step(zeros(env))
        assert done.all() == (k == 9)
    ep = info["episodes"]
    np.testing.assert_allclose(ep["stage_fraction"].sum(axis=1), 1.0)
    np.testing.assert_allclose(ep["stage_fraction"], [[0.1, 0.1, 0.1, 0.7]] * 8)
    assert (ep["length"] == 10).all()
    assert ep["failed"].tolist() == (start > 2.5).tolist()
    assert ep["success"].tolist() == (start <= 2.5).tolist()  # success is ALWAYS, but
    assert not (ep["success"] & ep["failed"]).any()  # never on a failed episode
    assert info["timeout"].tolist() == (start <= 2.5).tolist()


def test_episode_returns_and_costs_are_the_step_sums(make_env):
    task = replace(get_task("go1-backflip"), episode_s=0.3)
    from randomization.config import preset_off
    from s2r.env import EnvConfig, StageEnv

    env = StageEnv(EnvConfig(num_envs=3, nthread=1), preset_off(), task=task)
    rng = np.random.default_rng(0)
    ret, cst = 0.0, 0.0
    for _ in range(15):
        _, rew, cost, done, info = env.step(rng.normal(0, 0.3, (3, 12)))
        ret, cst = ret + rew, cst + cost
        assert not done.any() or done.all()
    ep = info["episodes"]
    np.testing.assert_allclose(ep["returns"], ret)
    np.testing.assert_allclose(ep["mean_costs"], cst / 15)
    np.testing.assert_allclose(ep["stage_fraction"].sum(axis=1), 1.0)


@pytest.mark.parametrize("task", ["go1-backflip", "go1-twohand", "h1-backflip", "h1-twohand"])
def test_observation_layout_and_privileged_state(make_env, task):
    env = make_env(task, num_envs=4, rand=RandomizationConfig(), seed=1)
    obs, *_ = env.step(zeros(env))
    for kind, dim in (("teacher", env.teacher_obs_dim), ("student", env.student_obs_dim)):
        layout = env.obs_layout(kind)
        assert sum(n for _, n in layout) == dim == obs[kind].shape[1]
        assert obs[kind].dtype == np.float32 and np.isfinite(obs[kind]).all()
    assert env.frame_dim == 3 + 3 * env.J + 3
    off, parts = 0, {}
    for name, size in env.obs_layout("teacher"):
        parts[name] = obs["teacher"][:, off : off + size]
        off += size
    s = env.state
    np.testing.assert_allclose(parts["friction"][:, 0], env.params["friction"], rtol=1e-6)
    np.testing.assert_allclose(parts["restitution"][:, 0], env.params["restitution"], rtol=1e-6)
    assert len(np.unique(env.params["friction"])) == 4  # per-env values
    np.testing.assert_allclose(parts["height"][:, 0], s.height, rtol=1e-6)
    np.testing.assert_allclose(parts["lin_vel"], s.lin_vel, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(parts["ang_vel"], s.ang_vel, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(parts["foot_contact"], s.foot_touch)
    np.testing.assert_array_equal(parts["stage_onehot"].argmax(axis=1), env.stage)
    # the teacher's frames are the student's newest three
    nf = env.frame_dim
    np.testing.assert_array_equal(obs["teacher"][:, : 3 * nf], obs["student"][:, : 3 * nf])


def test_friction_off_reports_the_model_contact_friction(make_env):
    env = make_env(num_envs=2)
    obs = env.reset_all()
    names = [n for n, _ in env.obs_layout("teacher")]
    i = sum(s for n, s in env.obs_layout("teacher")[: names.index("friction")])
    assert (obs["teacher"][:, i] == 1.0).all()  # floor 1.0 against foot 0.8: MuJoCo's max
    assert (obs["teacher"][:, i + 1] == 0.0).all()


def test_history_starts_with_the_first_frame_repeated(make_env):
    env = make_env(num_envs=2)
    obs = env.reset_all()
    nf = env.frame_dim
    frames = obs["student"].reshape(2, -1, nf)
    assert (frames == frames[:, :1]).all()
    obs2, *_ = env.step(np.ones((2, 12)))
    f2 = obs2["student"].reshape(2, -1, nf)
    np.testing.assert_array_equal(f2[:, 1:], frames[:, :-1])  # shifted by one, newest first
    np.testing.assert_allclose(f2[:, 0, 27:39], 1.0)  # the last action is in the new frame


def test_contact_thresholds_feet_or_calves(make_env):
    """Foot contact: foot or its calf > 10 N; privileged contact and link contact: > 1 N."""
    env = make_env(num_envs=5)
    lay = env.layout
    sd = np.zeros((5, lay.nsensordata))

    def put(env_i, adr, newton):
        sd[env_i, adr : adr + 3] = (0.0, 0.6 * newton, 0.8 * newton)  # norm = newton

    put(0, lay.groups["feet"][0], 12.0)  # FR foot 12 N
    put(1, lay.links["calf"][1][1], 15.0)  # FL calf's second geom 15 N
    put(2, lay.groups["feet"][2], 5.0)  # RR foot 5 N: touch, not contact
    put(3, lay.groups["base"][0], 2.0)  # trunk 2 N
    put(4, lay.links["thigh"][3][0], 0.5)  # RL thigh 0.5 N: nothing
    env.engine.sensordata = sd
    s = env._sim_state()
    assert s.foot_contact.tolist() == [
        [True, False, False, False],
        [False, True, False, False],
        [False, False, False, False],
        [False] * 4,
        [False] * 4,
    ]
    assert s.foot_touch[2].tolist() == [False, False, True, False]
    np.testing.assert_allclose(s.foot_force[0], [12.0, 0, 0, 0])
    assert s.link_contact["base"].tolist() == [False, False, False, True, False]
    assert s.link_contact["calf"].tolist() == [False, True, False, False, False]
    assert s.link_each["calf"].shape == (5, 4) and s.link_each["calf"][1].tolist() == [
        False,
        True,
        False,
        False,
    ]
    assert not s.link_contact["thigh"].any()


def test_start_time_max_caps_the_wait():
    from s2r.env import EnvConfig, StageEnv

    env = StageEnv(EnvConfig(num_envs=64, nthread=1, start_time_max=0.5))
    env.reset_all()
    assert env.start_time.max() <= 0.5
    env = StageEnv(EnvConfig(num_envs=64, nthread=1))
    env.reset_all()
    assert env.start_time.max() > 0.5  # the task's U[0, 5]
    cfg = EnvConfig.for_rollouts({"num_envs": 64, "start_time_max": 0.5}, seed=3)
    assert cfg.start_time_max is None and cfg.num_envs == 64 and cfg.seed == 3  # eval, distill
