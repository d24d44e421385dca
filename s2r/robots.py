"""Robot descriptions and MuJoCo model building.

A `RobotSpec` is plain data: joint order, default pose, PD gains, limits and the link groups
used for contacts (SPEC §1). `build_model` compiles the Menagerie scene with the paper's PD
actuators, the contact settings of a `ContactConfig` and contact sensors for every link group.
This module imports only numpy and mujoco: the deploy path uses it too.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np


class RobotModelNotFound(RuntimeError):
    """The Menagerie model could not be located or downloaded."""


@dataclass(frozen=True)
class RobotSpec:
    """Everything the simulator, the trainer and the hardware layer need to know of a robot."""

    name: str
    menagerie_name: str
    joint_names: tuple[str, ...]
    default_q: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    torque_limit: tuple[float, ...]
    q_min: tuple[float, ...]  # limits used by the joint-position cost
    q_max: tuple[float, ...]
    qd_max: float
    tau_cost_max: float
    hard_q_min: tuple[float, ...]  # hardware limits, clamps on every command
    hard_q_max: tuple[float, ...]
    start_height: float
    base_body: str
    imu_site: str
    # contact groups: name -> list of bodies (all their geoms) or "geom:NAME"
    feet: tuple[str, ...]
    body_links: dict[str, tuple[str, ...]] = field(default_factory=dict)
    fail_links: tuple[str, ...] = ()  # groups whose contact ends the episode
    action_scale: float = 0.25
    foot_geoms_are_bodies: bool = False
    # a body-link group, one link per foot in foot order, whose contact also counts as that
    # foot's contact (SPEC §1: "feet or calves")
    foot_link_group: str | None = None

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-joint tuples as float64 arrays."""
        keys = ("default_q", "kp", "kd", "torque_limit", "q_min", "q_max")
        out = {k: np.asarray(getattr(self, k), dtype=np.float64) for k in keys}
        out["hard_q_min"] = np.asarray(self.hard_q_min, dtype=np.float64)
        out["hard_q_max"] = np.asarray(self.hard_q_max, dtype=np.float64)
        return out


_LEGS = ("FR", "FL", "RR", "RL")
_GO1_JOINTS = tuple(f"{leg}_{j}_joint" for leg in _LEGS for j in ("hip", "thigh", "calf"))


def _per_leg(hip: float, thigh_front: float, thigh_rear: float, calf: float) -> tuple:
    out = []
    for leg in _LEGS:
        side = 1.0 if leg[1] == "L" else -1.0
        thigh = thigh_front if leg[0] == "F" else thigh_rear
        out += [side * hip, thigh, calf]
    return tuple(out)


GO1 = RobotSpec(
    name="go1",
    menagerie_name="unitree_go1",
    joint_names=_GO1_JOINTS,
    default_q=_per_leg(0.1, 0.8, 1.0, -1.5),
    kp=(20.0,) * 12,
    kd=(0.5,) * 12,
    torque_limit=(33.5,) * 12,
    q_min=(-0.5, -1.0, -2.6) * 4,
    q_max=(0.5, 4.0, -0.916) * 4,
    qd_max=20.0,
    tau_cost_max=33.5,
    hard_q_min=(-1.047, -0.663, -2.721) * 4,
    hard_q_max=(1.047, 2.966, -0.837) * 4,
    start_height=0.34,
    base_body="trunk",
    imu_site="imu",
    feet=tuple(f"geom:{leg}" for leg in _LEGS),
    body_links={
        "base": ("trunk",),
        "hip": tuple(f"{leg}_hip" for leg in _LEGS),
        "thigh": tuple(f"{leg}_thigh" for leg in _LEGS),
        "calf": tuple(f"calfgeoms:{leg}_calf" for leg in _LEGS),
    },
    fail_links=("base", "hip"),
    foot_link_group="calf",
)

_H1_JOINTS = (
    "left_hip_yaw", "left_hip_roll", "left_hip_pitch", "left_knee", "left_ankle",
    "right_hip_yaw", "right_hip_roll", "right_hip_pitch", "right_knee", "right_ankle",
    "torso",
    "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
    "right_shoulder_pitch", "right_shoulder_roll", "right_shoulder_yaw", "right_elbow",
)  # fmt: skip


def _h1_gains(arm_kp: float, arm_kd: float) -> tuple[tuple, tuple]:
    leg_kp, leg_kd = (200, 200, 200, 300, 40), (5, 5, 5, 6, 2)
    kp = leg_kp * 2 + (300,) + (arm_kp,) * 8
    kd = leg_kd * 2 + (6,) + (arm_kd,) * 8
    return tuple(float(x) for x in kp), tuple(float(x) for x in kd)


_H1_KP, _H1_KD = _h1_gains(100, 2)
_H1_LEG_DEFAULT = (0.0, 0.0, -0.35, 0.7, -0.35)
_H1_TORQUE = (200, 200, 200, 300, 40) * 2 + (200,) + (40, 40, 18, 18) * 2
_H1_QMIN = (-0.43, -0.43, -3.1, -0.26, -0.87) * 2 + (-2.35,) + (-2.87, -0.34, -1.3, -1.25) * 2
_H1_QMAX = (0.43, 0.43, 2.53, 2.05, 0.52) * 2 + (2.35,) + (2.87, 3.11, 4.45, 2.61) * 2

H1 = RobotSpec(
    name="h1",
    menagerie_name="unitree_h1",
    joint_names=_H1_JOINTS,
    default_q=_H1_LEG_DEFAULT * 2 + (0.0,) * 9,
    kp=_H1_KP,
    kd=_H1_KD,
    torque_limit=tuple(float(t) for t in _H1_TORQUE),
    q_min=_H1_QMIN,
    q_max=_H1_QMAX,
    qd_max=30.0,
    tau_cost_max=300.0,
    hard_q_min=_H1_QMIN,
    hard_q_max=_H1_QMAX,
    start_height=1.1,
    base_body="pelvis",
    imu_site="imu",
    feet=("left_ankle_link", "right_ankle_link"),
    body_links={
        "base": ("pelvis", "torso_link"),
        "leg": ("left_hip_pitch_link", "left_knee_link", "right_hip_pitch_link", "right_knee_link"),
        "hand": ("left_elbow_link", "right_elbow_link"),
    },
    fail_links=("base",),
    foot_geoms_are_bodies=True,
)

ROBOTS: dict[str, RobotSpec] = {"go1": GO1, "h1": H1}


def get_robot(name: str) -> RobotSpec:
    """The robot description by name ('go1' or 'h1')."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(ROBOTS)}") from None


@dataclass(frozen=True)
class ContactConfig:
    """The contact model; the default ('fast') and its measurements: docs/simulator.md.

    iterations caps the Newton solver: landing impacts need up to 12-13 iterations to
    converge, and with a cap of 4 an unconverged impact injects energy (blow-ups with the
    restitution randomization); 20 converges and costs only where the solver needs it.
    """

    cone: str = "pyramidal"  # 'pyramidal' | 'elliptic'
    impratio: float = 1.0
    foot_condim: int = 3
    iterations: int = 20
    ls_iterations: int = 8
    self_collision: bool = False
    timestep: float = 0.005
    # passive joint damping (N m s/rad) replacing the Menagerie's (hip 1, thigh/calf 2, there
    # to go with its kp-100 position servos); None keeps it. The paper's PD law brings its own
    # Kd 0.5, and its simulator has no passive damping: with the Menagerie's on top a full push
    # reaches half the take-off speed (docs/simulator.md)
    joint_damping: float | None = 0.0
    # solimp of the foot geoms; None keeps the Menagerie's soft Go1 foot (0.015 1 0.023)
    foot_solimp: tuple[float, ...] | None = None

    @classmethod
    def menagerie(cls) -> ContactConfig:
        """The settings the Menagerie Go1 ships with (elliptic cone, impratio 100, condim 6)."""
        return cls(
            cone="elliptic",
            impratio=100.0,
            foot_condim=6,
            iterations=100,
            ls_iterations=50,
            self_collision=True,
            joint_damping=None,
        )

    @classmethod
    def elliptic(cls) -> ContactConfig:
        """`fast`'s solver with the elliptic cone and MuJoCo's stiff default solimp on the
        feet. The pyramidal cone softens the normal as friction grows, and with the soft
        Menagerie foot a Go1 on friction 2.8 sinks 20 mm, far enough for the shank capsule
        above the foot to touch the floor: spurious body contacts (docs/simulator.md)."""
        return cls(cone="elliptic", foot_solimp=(0.9, 0.95, 0.001))

    @classmethod
    def named(cls, name: str) -> ContactConfig:
        if name == "fast":
            return cls()
        if name == "elliptic":
            return cls.elliptic()
        if name == "menagerie":
            return cls.menagerie()
        raise ValueError(f"unknown contact preset {name!r}; use 'elliptic', 'fast' or 'menagerie'")


def menagerie_scene(robot: RobotSpec) -> Path:
    """Path of the robot's Menagerie scene.xml, with a clear error if it cannot be had."""
    try:
        import mujoco_menagerie
    except ImportError as e:  # pragma: no cover - a dependency
        raise RobotModelNotFound("the 'mujoco-menagerie' package is not installed") from e
    root = os.environ.get("MENAGERIE_ROOT")
    if root:
        path = Path(root) / robot.menagerie_name / "scene.xml"
        if not path.is_file():
            raise RobotModelNotFound(
                f"MENAGERIE_ROOT={root} has no {robot.menagerie_name}/scene.xml; point it at a "
                "folder holding unitree_go1/ and unitree_h1/, or unset it to download the models"
            )
        return path
    try:
        folder = mujoco_menagerie.get(robot.menagerie_name).path(progress=None)
    except Exception as e:
        raise RobotModelNotFound(
            f"could not fetch the Menagerie model {robot.menagerie_name!r} ({e}). Connect to the "
            "internet once (it is cached), or set MENAGERIE_ROOT to a folder holding "
            f"{robot.menagerie_name}/"
        ) from e
    return Path(folder) / "scene.xml"


@dataclass
class SensorLayout:
    """Where each contact group sits in sensordata: group -> list of sensordata offsets.

    `links` splits each group by link: group -> one list of offsets per link of the group
    (a Go1 calf link has two collision geoms, hence two sensors).
    """

    groups: dict[str, list[int]]
    nsensordata: int
    links: dict[str, list[list[int]]] = field(default_factory=dict)


def _add_contact_sensor(spec: mujoco.MjSpec, objtype, objname: str, name: str) -> None:
    s = spec.add_sensor(
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=objtype,
        objname=objname,
        reftype=mujoco.mjtObj.mjOBJ_GEOM,
        refname="floor",
        name=name,
    )
    s.intprm[0] = 2  # data: force
    s.intprm[1] = 3  # reduce: net force
    s.intprm[2] = 1


def build_spec(robot: RobotSpec, contact: ContactConfig | None = None) -> mujoco.MjSpec:
    """The Menagerie scene with PD actuators, contact settings and contact sensors."""
    contact = contact or ContactConfig()
    spec = mujoco.MjSpec.from_file(str(menagerie_scene(robot)))
    spec.compiler.discardvisual = True
    opt = spec.option
    opt.timestep = contact.timestep
    opt.cone = (
        mujoco.mjtCone.mjCONE_PYRAMIDAL
        if contact.cone == "pyramidal"
        else mujoco.mjtCone.mjCONE_ELLIPTIC
    )
    opt.impratio = contact.impratio
    opt.iterations = contact.iterations
    opt.ls_iterations = contact.ls_iterations
    floor = spec.geom("floor")
    for g in spec.geoms:
        if g.condim == 6 or (g.condim > 3 and g.priority > 0):
            g.condim = contact.foot_condim
        if not contact.self_collision and g is not floor and (g.contype or g.conaffinity):
            # robot geoms collide with the floor only: floor has contype 1, robot conaffinity 1
            g.contype, g.conaffinity = 0, 1
    floor.contype, floor.conaffinity = 1, 1
    if contact.foot_solimp is not None:
        for foot in robot.feet:
            if foot.startswith("geom:"):
                g = spec.geom(foot[5:])
                g.solimp = list(contact.foot_solimp) + list(g.solimp[len(contact.foot_solimp) :])
    if contact.joint_damping is not None:
        for name in robot.joint_names:
            spec.joint(name).damping = [contact.joint_damping, 0.0, 0.0]  # linear term only
    # paper's PD law as a MuJoCo general actuator, evaluated every physics step:
    # tau = clip(kp * ctrl - kp * q - kd * qd, +-limit); strength and gain factors scale prm
    for a in list(spec.actuators):
        spec.delete(a)
    for j, name in enumerate(robot.joint_names):
        kp, kd, lim = robot.kp[j], robot.kd[j], robot.torque_limit[j]
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[kp] + [0.0] * 9,
            biasprm=[0.0, -kp, -kd] + [0.0] * 7,
            forcelimited=True,
            forcerange=[-lim, lim],
            ctrllimited=False,
        )
    for k in list(spec.keys):
        spec.delete(k)
    # contact sensors: feet first, then each body-link group, in a fixed order
    for i, foot in enumerate(robot.feet):
        if foot.startswith("geom:"):
            _add_contact_sensor(spec, mujoco.mjtObj.mjOBJ_GEOM, foot[5:], f"c_foot{i}")
        else:
            _add_contact_sensor(spec, mujoco.mjtObj.mjOBJ_BODY, foot, f"c_foot{i}")
    for group, links in robot.body_links.items():
        for li, link in enumerate(links):
            if link.startswith("calfgeoms:"):
                body = spec.body(link[10:])
                foot_names = {f[5:] for f in robot.feet}
                gi = 0
                for g in body.geoms:
                    if g.name in foot_names or not (g.contype or g.conaffinity):
                        continue
                    g.name = g.name or f"{body.name}_col{gi}"
                    _add_contact_sensor(
                        spec, mujoco.mjtObj.mjOBJ_GEOM, g.name, f"c_{group}{li}_{gi}"
                    )
                    gi += 1
            else:
                _add_contact_sensor(spec, mujoco.mjtObj.mjOBJ_BODY, link, f"c_{group}{li}")
    return spec


def build_model(robot: RobotSpec, contact: ContactConfig | None = None) -> mujoco.MjModel:
    """Compile the robot's training model (see `build_spec`)."""
    return build_spec(robot, contact).compile()


def sensor_layout(model: mujoco.MjModel, robot: RobotSpec) -> SensorLayout:
    """The sensordata offsets of each contact group of a model from `build_model`."""
    groups: dict[str, list[int]] = {"feet": []}
    for link in robot.body_links:
        groups[link] = []
    for link_i, _ in enumerate(robot.feet):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"c_foot{link_i}")
        groups["feet"].append(int(model.sensor_adr[sid]))
    links: dict[str, list[list[int]]] = {"feet": [[a] for a in groups["feet"]]}
    for group, members in robot.body_links.items():
        links[group] = [[] for _ in members]
    for s in range(model.nsensor):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s)
        for group in robot.body_links:
            rest = name[len(f"c_{group}") :]
            # c_{group}{link} or c_{group}{link}_{geom}; the link index must follow directly
            if name.startswith(f"c_{group}") and rest.split("_")[0].isdigit():
                adr = int(model.sensor_adr[s])
                groups[group].append(adr)
                links[group][int(rest.split("_")[0])].append(adr)
    return SensorLayout(groups=groups, nsensordata=int(model.nsensordata), links=links)


def joint_addresses(model: mujoco.MjModel, robot: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """qpos and qvel addresses of the robot's joints, in the robot's joint order."""
    qadr, vadr = [], []
    for name in robot.joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"joint {name!r} not in the {robot.name} model")
        qadr.append(model.jnt_qposadr[jid])
        vadr.append(model.jnt_dofadr[jid])
    return np.asarray(qadr), np.asarray(vadr)
