"""Every randomization item reaches the physics (or the observation) it is meant to change."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import zeros

from randomization.config import RandomizationConfig, preset_off

OFF = preset_off()


def only(**items) -> RandomizationConfig:
    """The 'off' preset with the named items switched on (with optional field overrides)."""
    kw = {k: replace(getattr(OFF, k), enabled=True, **v) for k, v in items.items()}
    return replace(OFF, **kw).validate()


def settle(env, steps: int) -> None:
    for _ in range(steps):
        env.step(zeros(env))


def test_friction_low_end_slides_further(make_env):
    env = make_env(num_envs=2, rand=only(friction={}))
    env.set_params({"friction": [0.1, 3.0]})
    fr = env.engine.per_env("geom_friction")[:, :, 0]
    assert (fr[0] == 0.1).all() and (fr[1] == 3.0).all()  # every geom, the floor included
    settle(env, 25)
    x0 = env.engine.qpos[:, 0].copy()
    env.engine.qvel[:, 0] += 1.5  # the same push
    settle(env, 25)
    slide = env.engine.qpos[:, 0] - x0
    assert slide[0] > 1.5 * slide[1] and slide[0] > 0.3


@pytest.mark.parametrize("strength", [0.9, 1.1])
def test_motor_strength_scales_the_torque(make_env, strength):
    env = make_env(num_envs=2, rand=only(motor_strength={}))
    env.set_params({"motor_strength": [1.0, strength]})
    rng = np.random.default_rng(0)
    q, qd = env.q0 + rng.uniform(-0.2, 0.2, 12), rng.uniform(-3, 3, 12)  # no clipping
    env.engine.qpos[:, env.qadr] = q
    env.engine.qvel[:, env.vadr] = qd
    env.engine.step(1)
    tau = env.engine.actuator_force
    assert np.abs(tau).max() < 33.5
    np.testing.assert_allclose(tau[1], strength * tau[0], rtol=1e-12)


def test_motor_offset_shifts_the_pd_steady_state(make_env):
    """Without load (gravity cancelled, floating) each joint settles at q* - offset, within
    the Menagerie joint friction band (frictionloss 0.2 N m / Kp 20 = 0.01 rad)."""
    env = make_env(num_envs=2, rand=only(motor_offset={}, gravity_offset={"lo": -10, "hi": 10}))
    offset = np.linspace(-0.05, 0.05, 12)
    env.set_params({"motor_offset": [np.zeros(12), offset], "gravity_offset": [0, 0, 9.81]})
    env.engine.qpos[:, 2] = 1.0
    settle(env, 50)
    s = env.state
    assert (s.height > 0.9).all() and np.abs(s.qd).max() < 0.05
    dq = s.q[1] - s.q[0]
    np.testing.assert_allclose(dq, -offset, atol=0.012)
    assert np.corrcoef(dq, -offset)[0, 1] > 0.95
    # the encoders read q + offset: the observed pose is the target in both envs
    obs = env.observe()["student"][:, 3:15]
    np.testing.assert_allclose(obs[1], obs[0], atol=0.012)


def test_kp_kd_factors_scale_the_gains(make_env):
    env = make_env(num_envs=3, rand=only(kp_factor={}, kd_factor={}))
    env.set_params({"kp_factor": [1.0, 1.3, 1.0], "kd_factor": [1.0, 1.0, 0.5]})
    # a position error at rest (Kp only), then a velocity at the target (Kd only)
    env.engine.qpos[:, env.qadr] = env.q0 - 0.1
    env.engine.ctrl[:] = env.q0
    env.engine.step(1)
    tau = env.engine.actuator_force.copy()
    np.testing.assert_allclose(tau[1], 1.3 * tau[0], rtol=1e-12)
    np.testing.assert_allclose(tau[2], tau[0], rtol=1e-12)
    env.engine.qpos[:, env.qadr] = env.q0
    env.engine.qvel[:, env.vadr] = 2.0
    env.engine.step(1)
    tau = env.engine.actuator_force.copy()
    np.testing.assert_allclose(tau[2], 0.5 * tau[0], rtol=1e-12)
    np.testing.assert_allclose(tau[1], tau[0], rtol=1e-12)


def test_added_mass_changes_mass_height_and_contact_force(make_env):
    env = make_env(num_envs=2, rand=only(added_mass={}))
    nominal = env.nominal["body_mass"][env.base_body]
    env.set_params({"added_mass": [-1.0, 3.0]})
    mass = env.engine.per_env("body_mass")[:, env.base_body]
    np.testing.assert_allclose(mass, [nominal - 1.0, nominal + 3.0])
    settle(env, 50)
    s = env.state
    support = s.foot_force.sum(axis=1)
    assert support[1] - support[0] == pytest.approx(4.0 * 9.81, rel=0.05)
    assert s.height[1] < s.height[0] - 0.01


def test_com_offset_moves_body_ipos_and_the_load(make_env):
    env = make_env(num_envs=2, rand=only(com_offset={}))
    env.set_params({"com_offset": [[-0.05, 0, 0], [0.05, 0, 0]]})
    ipos = env.engine.per_env("body_ipos")[:, env.base_body]
    nominal = env.nominal["body_ipos"][env.base_body]
    np.testing.assert_allclose(ipos, [nominal + [-0.05, 0, 0], nominal + [0.05, 0, 0]])
    settle(env, 50)
    f = env.state.foot_force
    front = f[:, :2].sum(axis=1) / f.sum(axis=1)  # FR, FL share of the weight
    assert front[1] > front[0] + 0.08


def test_restitution_changes_the_bounce(make_env):
    # the Menagerie's joint damping keeps the legs stiff: with the paper's PD alone a 0.8 m
    # drop folds them until the base touches (a fail, which resets the episode)
    env = make_env(num_envs=3, rand=only(restitution={"hi": 0.9}), joint_damping=None)
    env.set_params({"restitution": [0.0, 0.4, 0.9]})
    sol = env.engine.per_env("geom_solref")[:, 0]
    np.testing.assert_allclose(sol[0], [0.02, 1.0])  # e = 0: the nominal contact
    # the same contact stiffness 1 / (timeconst dampratio)^2, less damping
    np.testing.assert_allclose(sol[:, 0] * sol[:, 1], 0.02)
    assert sol[1, 1] < 1 and sol[2, 1] < sol[1, 1]
    env.engine.qpos[:, 2] = 0.8  # drop onto the feet
    vz = []
    for _ in range(25):
        env.step(zeros(env))
        vz.append(env.engine.qvel[:, 2].copy())
    vz = np.array(vz)
    impact = vz.argmin(axis=0)
    rebound = np.array([vz[impact[k] :, k].max() for k in range(3)])
    assert np.isfinite(vz).all() and vz.min() > -4.0  # a 0.8 m fall, ~3 m/s, no blow-up
    assert rebound[1] > rebound[0] + 0.1 and rebound[2] > rebound[1] + 0.1


def test_gravity_offset_reaches_opt_gravity_and_the_fall(make_env):
    env = make_env(num_envs=3, rand=only(gravity_offset={}))
    g = env.engine.per_env("opt.gravity")
    off = env.params["gravity_offset"]
    assert (np.abs(off) <= 1.0).all() and np.abs(off).max() > 0
    np.testing.assert_allclose(g, off + [0, 0, -9.81])
    env.set_params({"gravity_offset": [0.5, -1.0, 1.0]})
    np.testing.assert_allclose(g, [[0.5, -1.0, -8.81]] * 3)  # global: every env
    env.engine.qpos[:, 2] = 3.0
    env.engine.qvel[:] = 0.0
    v0 = env.engine.qvel[:, :3].copy()
    env.step(zeros(env))  # 20 ms of free fall
    np.testing.assert_allclose((env.engine.qvel[:, :3] - v0) / env.dt, g, rtol=0.02, atol=0.05)
    # projected gravity is the orientation's (world -z in the body frame), as released:
    # the IMU's gravity direction does not see the offset
    np.testing.assert_allclose(env.state.gravity_b[0], [0, 0, -1], atol=1e-3)


def test_gravity_is_redrawn_for_everyone_every_interval(make_env):
    env = make_env(num_envs=3, rand=only(gravity_offset={"interval_s": 0.1}))
    first = env.params["gravity_offset"].copy()
    assert (first == first[0]).all()  # one value for all envs
    settle(env, 5)  # 0.08 s: no new draw yet
    np.testing.assert_array_equal(env.params["gravity_offset"], first)
    settle(env, 1)  # the step starting at 0.1 s draws
    second = env.params["gravity_offset"]
    assert (second == second[0]).all() and not np.allclose(first, second)
    np.testing.assert_allclose(env.engine.per_env("opt.gravity"), second + [0, 0, -9.81])


def test_action_lag_delays_the_first_response(make_env):
    """Twins, one commanded, one not: their torques part exactly `lag` physics steps after
    the command (issued at physics step 0)."""
    from test_env_control import PhysicsRecorder

    lags = [0, 3, 6, 9]
    rand = only(action_lag={"lo": 0, "hi": 9})
    envs = [make_env(num_envs=4, rand=rand), make_env(num_envs=4, rand=rand)]
    recs = []
    for env in envs:
        env.set_params({"action_lag": lags})
        recs.append(PhysicsRecorder(env))
    a = zeros(envs[0])
    a[:, :] = 1.0
    for _ in range(4):
        envs[0].step(a)
        envs[1].step(zeros(envs[1]))
    diff = np.abs(np.array(recs[0].tau) - np.array(recs[1].tau)).max(axis=2)  # (step, env)
    first = np.argmax(diff > 1e-9, axis=0)
    assert first.tolist() == lags
    assert (diff[np.arange(16)[:, None] < np.array(lags)[None, :]] == 0).all()


def test_random_lags_are_whole_steps_in_range(make_env):
    env = make_env(num_envs=16, rand=only(action_lag={"lo": 2, "hi": 7}), seed=4)
    lag = env.params["action_lag"]
    assert lag.dtype == np.int64 and lag.min() >= 2 and lag.max() <= 7
    assert len(np.unique(lag)) > 2
    assert env.hist_len * env.cfg.decimation > 7


def test_pushes_change_the_base_velocity(make_env):
    push = only(push={"lo": 0.5, "hi": 0.5, "interval_s": 0.1})
    a, b = make_env(num_envs=1, rand=push), make_env(num_envs=1)
    for k in range(6):
        va, vb = a.engine.qvel[0, :2].copy(), b.engine.qvel[0, :2].copy()
        a.step(zeros(a))
        b.step(zeros(b))
        diff = (a.engine.qvel[0, :2] - va) - (b.engine.qvel[0, :2] - vb)
        if k < 5:
            np.testing.assert_allclose(diff, 0.0, atol=1e-9)  # same robot, same physics
    assert (diff > 0.3).all()  # the push at t = 0.1 s: +0.5 m/s in x and y, minus friction


def test_reset_pose_and_base_velocity_within_bounds(make_env):
    env = make_env(num_envs=16, rand=only(reset_joint_scale={}, reset_base_vel={}), seed=3)
    q = env.engine.qpos[:, env.qadr]
    scale = q / env.q0
    hard = np.isclose(q, env.robot.hard_q_min) | np.isclose(q, env.robot.hard_q_max)
    assert ((scale >= 0.5 - 1e-12) & (scale <= 1.5 + 1e-12) | hard).all()
    assert scale.std() > 0.1
    v = env.engine.qvel[:, :6]  # linear and angular
    assert (np.abs(v) <= 0.5).all() and v.std() > 0.1
    assert (np.abs(v[:, 3:]) > 0).all()


def test_observation_noise_bounds_and_zero_mean(make_env):
    rand = only(noise_gravity={}, noise_q={}, noise_qd={})
    env = make_env(num_envs=16, rand=rand, seed=2)
    s = env.state
    clean = np.concatenate([s.gravity_b, s.q - env.q0, s.qd], axis=1)  # the frame without noise
    noise = np.stack([env.observe()["student"][:, : 3 + 24] - clean for _ in range(40)])
    for sl, bound in ((slice(0, 3), 0.05), (slice(3, 15), 0.01), (slice(15, 27), 1.5)):
        x = noise[:, :, sl]
        assert np.abs(x).max() <= bound * (1 + 1e-5)
        assert np.abs(x).max() > 0.9 * bound  # uses the whole range
        sem = bound / np.sqrt(3) / np.sqrt(x.size)  # std of U[-b, b] is b / sqrt(3)
        assert abs(x.mean()) < 4 * sem
    assert np.abs(noise[1] - noise[0]).max() > 0  # drawn afresh every observation


def test_wtw_defaults_in_one_env(make_env):
    """The default randomization: ranges of SPEC §4 per env."""
    env = make_env(num_envs=64, rand=RandomizationConfig(), seed=0)
    p = env.params
    for name, lo, hi in (
        ("friction", 0.1, 3.0),
        ("restitution", 0.0, 0.4),
        ("added_mass", -1.0, 3.0),
        ("motor_strength", 0.9, 1.1),
        ("motor_offset", -0.02, 0.02),
        ("gravity_offset", -1.0, 1.0),
    ):
        assert p[name].min() >= lo and p[name].max() <= hi, name
    assert (p["action_lag"] == 6).all()
    assert (p["com_offset"] == 0).all() and (p["kp_factor"] == 1).all()


def test_high_friction_sinks_the_pyramidal_foot_until_the_shank_touches(make_env):
    """MuJoCo's pyramidal cone softens the normal as friction grows: on friction 2.8 the soft
    Menagerie foot sinks until the shank capsule above it touches the floor, a body contact
    while just standing. The 'elliptic' preset (elliptic cone, stiff feet) has none."""
    calf = {}
    for contact in ("fast", "elliptic"):
        env = make_env(num_envs=2, rand=only(friction={}), contact=contact)
        env.set_params({"friction": [0.8, 2.8]})
        touched = np.zeros(2)
        for _ in range(40):
            env.step(zeros(env))
            touched += env.state.link_contact["calf"]
        calf[contact] = touched
    assert calf["fast"][0] == 0 and calf["fast"][1] > 10
    assert calf["elliptic"].sum() == 0
