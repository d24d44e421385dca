"""The deploy observation is the simulator's, and the mock applies the commanded motor law."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hardware_testutil import go1_contract

from hardware.observation import ObservationBuilder, projected_gravity, trigger_command
from hardware.sim import Go1Sim, SimConfig
from hardware.types import POS_STOP_F, JointCommand
from randomization.config import load_randomization
from s2r.contract import ContractError
from s2r.env import EnvConfig, StageEnv
from s2r.env import trigger_command as env_trigger
from s2r.robots import GO1


def test_observation_matches_the_simulator() -> None:
    env = StageEnv(EnvConfig(num_envs=1, nthread=1), load_randomization("off"))
    ob = ObservationBuilder(go1_contract())
    rng = np.random.default_rng(0)
    obs = env.reset_all()["student"][0]
    last = np.zeros(12)
    done = np.zeros(1, dtype=bool)
    for step in range(25):
        if done[0]:  # random actions may end the episode: the env's history restarts
            break
        e = env.engine
        frame = ob.frame(
            e.qpos[0, 3:7], e.qpos[0, env.qadr], e.qvel[0, env.vadr], last, env.command[0]
        )
        mine = ob.push(frame)
        assert mine.shape == (420,) and mine.dtype == np.float32
        np.testing.assert_allclose(mine, obs, atol=1e-6, err_msg=f"step {step}")
        if step == 0:  # a fresh start repeats the first frame
            assert np.allclose(mine.reshape(10, 42), mine[:42])
        a = rng.normal(0, 3, 12)
        last = np.clip(a, -10, 10)
        out, _, _, done, _ = env.step(a[None])
        obs = out["student"][0]
    assert step >= 15, f"the episode ended after {step} steps"


@pytest.mark.parametrize("t", [None, -0.5, -1e-9, 0.0, 0.1, 0.2 - 1e-9, 0.2, 0.35, 7.0])
def test_trigger_one_hot_matches_the_simulator(t) -> None:
    sim = env_trigger(np.array([np.nan if t is None else t]))[0]
    assert (trigger_command(t) == sim).all()


def test_projected_gravity() -> None:
    assert np.allclose(projected_gravity([1, 0, 0, 0]), [0, 0, -1])
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)  # 90 deg nose down (pitch +pi/2 about y)
    assert np.allclose(projected_gravity([c, 0, s, 0]), [1, 0, 0], atol=1e-12)


def test_teacher_layout_is_refused() -> None:
    c = go1_contract()
    c.obs_layout = c.obs_layout + [("lin_vel", 3)]
    c.obs_dim += 3
    with pytest.raises(ContractError):
        ObservationBuilder(c)


def test_mock_applies_the_commanded_motor_law() -> None:
    sim = Go1Sim(GO1, SimConfig(motor_strength=0.9))
    m, d = sim.model, sim.data
    rng = np.random.default_rng(1)
    d.qvel[sim.vadr] = rng.normal(0, 2, 12)
    mujoco.mj_forward(m, d)
    q, dq = sim.joint_q(), sim.joint_dq()
    cmd = JointCommand.position(q + rng.normal(0, 0.3, 12), rng.uniform(5, 60, 12), 2.0)
    cmd.dq = rng.normal(0, 1, 12)
    cmd.tau_ff = rng.normal(0, 5, 12)
    cmd.q[0], cmd.kp[0] = q[0] + 1.0, 60.0  # 60 N m asked: clipped at 33.5
    sim.apply(cmd)
    mujoco.mj_forward(m, d)
    law = cmd.tau_ff + cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq)
    want = np.clip(0.9 * law, -33.5, 33.5)
    np.testing.assert_allclose(sim.joint_tau(), want, atol=1e-9)
    assert (np.abs(want) == 33.5).any()  # the clip was exercised
    sim.apply(JointCommand.damping(12, 3.0))  # q* = PosStopF: the position term is off
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(sim.joint_tau(), np.clip(0.9 * -3.0 * dq, -33.5, 33.5))
    assert POS_STOP_F > 1e9


def test_mock_imu_and_feet() -> None:
    sim = Go1Sim(GO1)
    sim.apply(JointCommand.position(np.asarray(GO1.default_q), 20, 0.5))
    sim.step(500)
    quat, gyro, acc = sim.imu()
    _, base_quat = sim.base_pose()
    assert np.allclose(quat, base_quat, atol=1e-12)  # imu site = trunk frame, same instant
    assert 9.0 < acc[2] < 10.6 and np.abs(gyro).max() < 0.5
    ff = sim.foot_force()
    assert (ff > 10).all() and 100 < ff.sum() < 200  # ~13 kg on four feet
