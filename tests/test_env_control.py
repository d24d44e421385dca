"""The control path of StageEnv: PD law, action delay (per substep), EMA filter, resets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import zeros

from randomization.config import RandomizationConfig, preset_off


def lag_config(lo: int, hi: int | None = None) -> RandomizationConfig:
    off = preset_off()
    return replace(off, action_lag=replace(off.action_lag, lo=lo, hi=lo if hi is None else hi))


class PhysicsRecorder:
    """Splits the engine's steps into single physics steps and records ctrl and the torque."""

    def __init__(self, env):
        self.env, self.ctrl, self.tau = env, [], []
        self._step = env.engine.step
        env.engine.step = self.step

    def step(self, nstep: int, ids=None) -> None:
        for _ in range(nstep):
            self.ctrl.append(self.env.engine.ctrl.copy())
            self._step(1, ids)
            self.tau.append(self.env.engine.actuator_force.copy())  # computed in that step


def hand_pd(env, q_target, q, qd, strength=1.0, offset=0.0, kpf=1.0, kdf=1.0):
    """SPEC §1: torque = clip(strength (Kp kpf (q* - q - offset) - Kd kdf qd), +-limit)."""
    lim = np.asarray(env.robot.torque_limit)
    raw = strength * (env.kp * kpf * (q_target - q - offset) - env.kd * kdf * qd)
    return np.clip(raw, -lim, lim)


@pytest.mark.parametrize("task", ["go1-backflip", "h1-backflip"])
def test_pd_law_matches_a_hand_computation(make_env, task):
    env = make_env(task, num_envs=1, rand=lag_config(0), decimation=1, ema=1.0)
    rng = np.random.default_rng(1)
    J = env.J
    strength, offset = 0.9, rng.uniform(-0.02, 0.02, J)
    env.set_params({"motor_strength": strength, "motor_offset": offset})
    q = env.q0 + rng.uniform(-0.3, 0.3, J)
    qd = rng.uniform(-5, 5, J)
    action = rng.uniform(-4, 4, (1, J))
    # joint 0: at q0, at rest, a 1.8 rad target error: 20 * 1.8 = 36 N m before the strength
    q[0], qd[0], action[0, 0] = env.q0[0], 0.0, 7.2
    action[0, 1] = -10.0  # joint 1: -2.5 rad, clipped at the limit
    q[1], qd[1] = env.q0[1], 0.0
    env.engine.qpos[0, env.qadr] = q
    env.engine.qvel[0, env.vadr] = qd
    env.step(action)
    q_target = env.q0 + env.robot.action_scale * action[0]
    want = hand_pd(env, q_target, q, qd, strength, offset)
    tau = env.state.tau[0]
    np.testing.assert_allclose(tau, want, rtol=1e-9, atol=1e-9)
    lim = np.asarray(env.robot.torque_limit)
    assert (np.abs(tau) >= lim - 1e-9).any() and (np.abs(tau) < lim).any()  # both regimes
    if task == "go1-backflip":
        # strength scales before the clip: 0.9 * 20 * (1.8 - offset), not 0.9 * 33.5
        assert tau[0] == pytest.approx(0.9 * 20 * (1.8 - offset[0]), rel=1e-9)
        assert tau[0] > 0.9 * 33.5 + 1.0


def test_pd_gain_factors_scale_the_actuators(make_env):
    env = make_env(num_envs=2, rand=lag_config(0))
    env.set_params({"motor_strength": [1.0, 1.1], "kp_factor": [1.0, 1.3], "kd_factor": [1.0, 0.5]})
    gain = env.engine.per_env("actuator_gainprm")[:, :, 0]
    bias = env.engine.per_env("actuator_biasprm")[:, :, :3]
    np.testing.assert_allclose(gain[1], 1.1 * 1.3 * env.kp)
    np.testing.assert_allclose(bias[1, :, 1], -1.1 * 1.3 * env.kp)
    np.testing.assert_allclose(bias[1, :, 2], -1.1 * 0.5 * env.kd)
    np.testing.assert_allclose(gain[0], env.kp)


@pytest.mark.parametrize("lag", [0, 1, 3, 4, 6, 8])
def test_action_delay_is_exactly_lag_physics_steps(make_env, lag):
    env = make_env(num_envs=1, rand=lag_config(lag), decimation=4)
    rec = PhysicsRecorder(env)
    for _ in range(3):
        env.step(zeros(env))
    t0 = 3  # the control step whose action changes
    a = zeros(env)
    a[0, :] = 2.0
    for _ in range(4):
        env.step(a)
    ctrl = np.array(rec.ctrl)[:, 0, :]
    changed = np.flatnonzero(np.any(np.abs(ctrl - ctrl[0]) > 1e-12, axis=1))
    assert changed[0] == t0 * 4 + lag
    # the torque answers in the same physics step (it is computed from that step's ctrl)
    tau = np.array(rec.tau)[:, 0, 0]
    assert abs(tau[t0 * 4 + lag] - tau[t0 * 4 + lag - 1]) > 0.1
    # and the ctrl of each physics step is the target issued `lag` steps earlier
    q_targets = [env.q0] * 3 + [env.q0 + 0.25 * 2.0 * (1 - 0.5 ** (k + 1)) for k in range(4)]
    for p in range(len(ctrl)):
        issued = (p - lag) // 4  # control step of the active target
        want = env.q0 if issued < 0 else q_targets[issued]
        np.testing.assert_allclose(ctrl[p], want, atol=1e-12)


def test_per_env_lags_within_one_batch(make_env):
    env = make_env(num_envs=3, rand=lag_config(0, 9), decimation=4)
    env.set_params({"action_lag": [0, 5, 9]})
    rec = PhysicsRecorder(env)
    env.step(zeros(env))
    a = zeros(env)
    a[:, :] = 1.0
    for _ in range(4):
        env.step(a)
    ctrl = np.array(rec.ctrl)
    for e, lag in enumerate([0, 5, 9]):
        changed = np.flatnonzero(np.any(np.abs(ctrl[:, e] - ctrl[0, e]) > 1e-12, axis=1))
        assert changed[0] == 4 + lag


def test_ema_filter(make_env):
    for ema in (0.5, 0.3):
        env = make_env(num_envs=2, rand=lag_config(0), ema=ema)
        q = env.q_target.copy()
        rng = np.random.default_rng(0)
        for _ in range(5):
            a = rng.uniform(-3, 3, (2, env.J))
            env.step(a)
            q = ema * (env.q0 + 0.25 * a) + (1 - ema) * q
            np.testing.assert_allclose(env.q_target, q, atol=1e-12)
            np.testing.assert_allclose(env.target_buf[:, -1], q, atol=1e-12)
        # the released clip of the action at 10
        big = np.full((2, env.J), 50.0)
        before = env.q_target.copy()
        env.step(big)
        np.testing.assert_allclose(env.q_target, ema * (env.q0 + 2.5) + (1 - ema) * before)


def test_action_checks(make_env):
    env = make_env(num_envs=2)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 3)))
    bad = zeros(env)
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)


def test_reset_touches_only_finished_envs(make_env):
    """Twins A and B; in B envs 1 and 5 time out: every other env's state is bit-identical."""
    rand = RandomizationConfig()  # the full randomization, resets draw from the rng
    a, b = make_env(num_envs=8, rand=rand, seed=3), make_env(num_envs=8, rand=rand, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        act = rng.normal(0, 0.5, (8, 12))
        a.step(act)
        b.step(act)
    finished = np.array([1, 5])
    b.step_count[finished] = b.max_steps - 1
    act = rng.normal(0, 0.5, (8, 12))
    _, _, _, done_a, _ = a.step(act)
    _, _, _, done_b, info = b.step(act)
    assert done_b[finished].all() and info["timeout"][finished].all()
    keep = np.setdiff1d(np.arange(8), np.flatnonzero(done_a | done_b))
    assert len(keep) >= 5
    for name in ("qpos", "qvel", "ctrl"):
        np.testing.assert_array_equal(getattr(a.engine, name)[keep], getattr(b.engine, name)[keep])
    for name in ("stage", "step_count", "stage_steps", "turn", "start_time", "q_target"):
        np.testing.assert_array_equal(getattr(a, name)[keep], getattr(b, name)[keep])
    for name, val in a.params.items():
        np.testing.assert_array_equal(val[keep], b.params[name][keep])
    np.testing.assert_array_equal(a.hist_student[keep, 1:], b.hist_student[keep, 1:])
    # the finished envs start afresh
    assert (b.step_count[finished] == 0).all() and (b.stage[finished] == 0).all()
    np.testing.assert_allclose(b.engine.qpos[finished, 3:7], [[1, 0, 0, 0]] * 2, atol=1e-3)


def test_reset_all_returns_the_new_state(make_env):
    env = make_env(num_envs=2)
    for _ in range(30):
        env.step(np.full((2, 12), 3.0))
    obs = env.reset_all()
    assert (env.step_count == 0).all()
    np.testing.assert_allclose(env.state.height, env.engine.qpos[:, 2])
    np.testing.assert_allclose(
        obs["student"][:, 3:15], env.engine.qpos[:, env.qadr] - env.q0, atol=1e-6
    )


def test_reset_pose_never_starts_inside_the_floor(make_env):
    env = make_env(num_envs=16, rand=RandomizationConfig(), seed=5)
    low = env._lowest_point(env.engine.qpos.copy())
    assert low.min() > -1e-9
    assert (env.engine.qpos[:, 2] >= env.robot.start_height - 1e-12).all()
    assert (np.abs(low) < 1e-9).sum() >= 1  # some were lifted to just touch


def test_unstable_simulation_ends_only_its_episode(make_env):
    env = make_env(num_envs=3)
    env.step(zeros(env))
    env.engine.qvel[1, 6:] = 1e30  # diverges: MuJoCo resets that simulation
    _, rew, cost, done, info = env.step(zeros(env))
    assert info["unstable"].tolist() == [False, True, False]
    assert done.tolist() == [False, True, False] and info["failed"][1]
    assert np.isfinite(rew).all() and np.isfinite(cost).all()
    assert env.step_count.tolist() == [2, 0, 2]


def test_state_after_partial_refresh_equals_a_full_recompute(make_env):
    env = make_env(num_envs=6, rand=RandomizationConfig(), seed=4)
    env.step_count[[0, 4]] = env.max_steps - 1
    _, rew, cost, done, _ = env.step(np.full((6, 12), 0.2))
    assert done[[0, 4]].all()
    kept = {
        f: getattr(env.state, f)
        for f in (
            "height",
            "rot",
            "q",
            "tau",
            "foot_force",
            "t",
            "foot_contact",
            "foot_touch",
            "stage_time",
        )
    }
    kept_links = {g: v.copy() for g, v in env.state.link_each.items()}
    fresh = env._sim_state()
    for name, val in kept.items():
        np.testing.assert_array_equal(val, getattr(fresh, name), err_msg=name)
    for g, v in kept_links.items():
        np.testing.assert_array_equal(v, fresh.link_each[g])


def test_shared_formula_cache_gives_the_same_values(make_env):
    from s2r.tasks.base import evaluate_stagewise

    env = make_env(num_envs=8, rand=RandomizationConfig(), seed=5)
    env.stage[:] = np.arange(8) % 5
    for _ in range(3):
        env.step(np.full((8, 12), 0.5))
    s, t = env.state, env.task
    cache: dict = {}
    a = evaluate_stagewise(t.rewards, env.stage, s, t.stages, lambda x: 0.0, cache)
    b = evaluate_stagewise(t.costs, env.stage, s, t.stages, lambda x: x.threshold, cache)
    np.testing.assert_array_equal(
        a, evaluate_stagewise(t.rewards, env.stage, s, t.stages, lambda x: 0.0)
    )
    np.testing.assert_array_equal(
        b, evaluate_stagewise(t.costs, env.stage, s, t.stages, lambda x: x.threshold)
    )


def test_joint_damping_is_the_pd_law_alone_unless_asked(make_env):
    from s2r.env import EnvConfig
    from s2r.robots import GO1, ContactConfig, build_model

    # the paper's PD brings Kd; the model adds no passive damping by default
    assert np.all(build_model(GO1).dof_damping[6:] == 0.0)
    menagerie = build_model(GO1, ContactConfig(joint_damping=None)).dof_damping[6:]
    assert np.allclose(menagerie, [1.0, 2.0, 2.0] * 4)
    assert np.all(make_env().model.dof_damping[6:] == 0.0)
    assert np.allclose(make_env(joint_damping=None).model.dof_damping[6:], menagerie)
    assert np.allclose(make_env(joint_damping=0.7).model.dof_damping[6:], 0.7)
    # checkpoints from before the option trained with the Menagerie's damping
    assert EnvConfig.from_saved({"task": "go1-backflip"}).joint_damping is None
    assert EnvConfig.from_saved({"task": "go1-backflip", "joint_damping": 0.0}).joint_damping == 0
    assert EnvConfig.for_rollouts({}).joint_damping is None


def test_passive_damping_slows_a_saturated_swing(make_env):
    """Same saturated torque on every joint: the damped legs end the swing slower."""
    speeds = []
    for damping in (0.0, None):
        env = make_env(num_envs=1, joint_damping=damping)
        env.engine.ctrl[:] = env.q0 + 3.0  # far beyond reach: torques at their limit
        env.engine.step(10)
        speeds.append(np.abs(env.engine.qvel[0, 6:]).mean())
    assert speeds[1] < 0.8 * speeds[0]
