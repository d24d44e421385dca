"""The simulated Go1 behind the mock backend and the fake robots (UDP server, CAN motor bus).

The training robot description (`s2r.robots.build_spec`) at physics dt 0.002, so one driver
tick is one physics step, plus IMU sensors on the trunk 'imu' site. The commanded motor law
tau = tau_ff + Kp (q* - q) + Kd (dq* - dq) is applied by writing the general actuators'
gains every tick (gain 1, ctrl = tau_ff + Kp q* + Kd dq*, bias -Kp q - Kd dq), clipped at the
torque limit. A `SimConfig` picks a randomization so the mock is not the training sim.
Only this module (and the mock-side modules that use it) imports MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from s2r.robots import ContactConfig, RobotSpec, build_spec, joint_addresses, sensor_layout

from .types import MODE_DAMPING, MODE_SERVO, JointCommand, pos_off, vel_off

LYING_Q = (0.0, 1.1, -2.7)  # per leg: hip, thigh, calf of a Go1 resting on its belly
PASSIVE_KD = 0.3  # N m s/rad of a motor in the SDK's mode 0x00


@dataclass
class SimConfig:
    """Physics of the simulated robot: where it differs from the training sim."""

    contact: str = "elliptic"  # ContactConfig preset: elliptic (training) | fast | menagerie
    friction: float = 0.8  # sliding friction of every geom (training: U[0.1, 3])
    motor_strength: float = 0.95  # scales every motor torque
    added_mass: float = 1.0  # kg on the trunk (a battery, a payload)
    motor_offset: float = 0.0  # rad added to every joint encoder reading
    start: str = "standing"  # 'standing' (default pose at start height) | 'lying'
    timestep: float = 0.002


class Go1Sim:
    """One MjData stepped one physics step per driver tick."""

    def __init__(self, robot: RobotSpec, cfg: SimConfig | None = None):
        self.robot = robot
        self.cfg = cfg = cfg or SimConfig()
        contact = ContactConfig.named(cfg.contact)
        contact = ContactConfig(**{**contact.__dict__, "timestep": cfg.timestep})
        spec = build_spec(robot, contact)
        for kind, name in (
            (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "imu_quat"),
            (mujoco.mjtSensor.mjSENS_GYRO, "imu_gyro"),
            (mujoco.mjtSensor.mjSENS_ACCELEROMETER, "imu_acc"),
        ):
            spec.add_sensor(
                type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=robot.imu_site, name=name
            )
        self.model = m = spec.compile()
        self.data = mujoco.MjData(m)
        self.qadr, self.vadr = joint_addresses(m, robot)
        self.feet = np.asarray(sensor_layout(m, robot).groups["feet"])
        self._imu = {
            n: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)])
            for n in ("imu_quat", "imu_gyro", "imu_acc")
        }
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.base_body)
        m.geom_friction[:, 0] = cfg.friction
        m.body_mass[base] += cfg.added_mass
        mujoco.mj_setConst(m, self.data)
        self.J = robot.num_joints
        self.limit = np.asarray(robot.torque_limit, dtype=np.float64)
        self.offset = np.full(self.J, cfg.motor_offset)
        self.ticks = 0
        self.reset()

    def reset(self) -> None:
        """Put the robot at its start pose, motors off, and compute the sensors."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[2] = self.robot.start_height
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        q0 = np.asarray(self.robot.default_q)
        if self.cfg.start == "lying":
            q0 = np.asarray(LYING_Q * (self.J // 3))
            d.qpos[2] = 0.12
        elif self.cfg.start != "standing":
            raise ValueError(f"start must be 'standing' or 'lying', not {self.cfg.start!r}")
        d.qpos[self.qadr] = q0
        self.apply(JointCommand.position(q0 - 0.0, self.robot.kp, self.robot.kd))
        mujoco.mj_forward(m, d)
        if self.cfg.start == "lying":  # let it come to rest on the floor
            self.apply(JointCommand.damping(self.J, 1.0))
            for _ in range(300):
                mujoco.mj_step(m, d)
        self.ticks = 0

    def apply(self, cmd: JointCommand) -> None:
        """Set the motor law of the next steps from a command (sentinels and modes honoured)."""
        m = self.model
        kp = np.where(pos_off(cmd.q), 0.0, cmd.kp)
        qd = np.where(pos_off(cmd.q), 0.0, cmd.q) - self.offset
        kd = np.where(vel_off(cmd.dq), 0.0, cmd.kd)
        dqd = np.where(vel_off(cmd.dq), 0.0, cmd.dq)
        tau = cmd.tau_ff.copy()
        servo = cmd.mode == MODE_SERVO
        passive = cmd.mode == MODE_DAMPING
        kp, tau = np.where(servo, kp, 0.0), np.where(servo, tau, 0.0)
        kd = np.where(servo, kd, np.where(passive, PASSIVE_KD, 0.0))
        dqd = np.where(servo, dqd, 0.0)
        s = self.cfg.motor_strength
        m.actuator_gainprm[:, 0] = s
        m.actuator_biasprm[:, 1] = -s * kp
        m.actuator_biasprm[:, 2] = -s * kd
        self.data.ctrl[:] = tau + kp * qd + kd * dqd

    def step(self, n: int = 1) -> None:
        """n physics steps, then the sensors of the new state (mj_step leaves them one step
        behind qpos: a reading must be of one instant)."""
        mujoco.mj_step(self.model, self.data, n)
        mujoco.mj_forward(self.model, self.data)
        self.ticks += n

    # -------------------------------------------------------------- readings (true values)
    def joint_q(self) -> np.ndarray:
        return self.data.qpos[self.qadr] + self.offset

    def joint_dq(self) -> np.ndarray:
        return self.data.qvel[self.vadr].copy()

    def joint_tau(self) -> np.ndarray:
        return self.data.actuator_force.copy()

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(quat wxyz, gyro, accelerometer) at the IMU site."""
        sd, a = self.data.sensordata, self._imu
        return (
            sd[a["imu_quat"] : a["imu_quat"] + 4].copy(),
            sd[a["imu_gyro"] : a["imu_gyro"] + 3].copy(),
            sd[a["imu_acc"] : a["imu_acc"] + 3].copy(),
        )

    def foot_force(self) -> np.ndarray:
        """Net contact force magnitude of each foot, N."""
        sd = self.data.sensordata
        return np.linalg.norm(sd[self.feet[:, None] + np.arange(3)], axis=1)

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The true trunk position and quaternion (free joint)."""
        return self.data.qpos[0:3].copy(), self.data.qpos[3:7].copy()
