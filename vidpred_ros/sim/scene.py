"""A physically simulated version of the paper's data collection (appendix A), in PyBullet.

A KUKA iiwa arm pushes objects in a bin seen by a perspective camera that looks
into the bin from the side opposite the arm, so the arm occludes what it
passes over. Objects come from PyBullet's 1,000 procedurally generated meshes,
split into disjoint "seen" and "novel" sets; colours, lighting, mass and
friction are drawn per scene. With ``physics="random"`` each object's mass,
friction and centre of mass are drawn again before every push (``HiddenPhysics``),
so that the camera cannot tell how a push will turn out. Everything is a function
of the seed.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.robot.motions import PushBox
from vidpred_ros.sim.camera import CameraSetup


@contextlib.contextmanager
def silenced_c_output():
    """PyBullet's C code prints its build time at import and "argv[0]=" at every connection, to stderr and
    stdout; a verb's output (JSON, --help) stays clean without them. Flushes both sides of the redirection."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with silenced_c_output():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient

FRAME_RATE_HZ = 10.0
PHYSICS_HZ = 240
SUBSTEPS = int(PHYSICS_HZ / FRAME_RATE_HZ)

#: PyBullet's random_urdfs 000..999: the first 800 are "seen", the last 200 "novel" (``draw_objects``
#: skips a mesh that cannot be simulated).
OBJECT_SETS: dict[str, range] = {"seen": range(0, 800), "novel": range(800, 1000)}

TRAY_CENTER = np.array([0.55, 0.0])
TRAY_INNER_HALF = 0.25        # metres from the centre to the inside of a wall, less a margin
PUSH_HEIGHT = 0.075           # tool link height while pushing: its tip ~1.5 cm above the bin floor
HOVER_HEIGHT = 0.25
#: Where the recorded motions go (``robot.motions``); a motion lifts by the hover height, to 0.325 m.
PUSH_BOX = PushBox(tuple(TRAY_CENTER), (TRAY_INNER_HALF, TRAY_INNER_HALF), PUSH_HEIGHT, HOVER_HEIGHT,
                   PUSH_HEIGHT + HOVER_HEIGHT)
#: Where the arm waits between motions: up and behind, out of the camera's view.
RETRACT_POSITION = np.array([0.15, 0.62, 0.45])
DOWN = (math.pi, 0.0, 0.0)    # tool pointing down, its x axis along +x (roll, pitch, yaw)
ARM_LINKS = 7
TOOL_LINK = 6
MESH_SCALE = 0.015            # random_urdfs' own mesh scale (their URDFs'), before the scene's globalScaling
JOINT_NAMES = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, ARM_LINKS + 1))  # the KUKA iiwa URDF's

#: "scene": mass and friction drawn once per scene, the centre of mass where the mesh has it; "random":
#: mass, friction and centre of mass drawn for every push (``PushScene.draw_hidden_physics``).
PHYSICS = ("scene", "random")
#: The ranges ``physics="random"`` draws from: mass log-uniform (kg), lateral friction uniform, and the
#: centre of mass moved on each axis by up to this fraction of the object's half-size at rest.
RANDOM_MASS_KG = (0.02, 1.0)
RANDOM_FRICTION = (0.1, 1.0)
RANDOM_COM_FRACTION = 0.4


@dataclass
class SceneOptions:
    objects: str = "seen"
    num_objects: int = 6
    camera: CameraSetup = field(default_factory=CameraSetup)
    physics: str = "scene"


@dataclass(frozen=True)
class HiddenPhysics:
    """What ``physics="random"`` gave one object for one push: not in any recorded topic, only in the
    push's start event, for analysis."""

    mass_kg: float
    friction: float
    com_offset_m: tuple[float, float, float]   # centre of mass from the mesh's origin, in the object's frame

    def to_dict(self) -> dict[str, object]:
        return {"mass_kg": round(self.mass_kg, 5), "friction": round(self.friction, 5),
                "com_offset_m": [round(v, 5) for v in self.com_offset_m]}


@dataclass
class Frame:
    """One 10 Hz sample: what a robot driver publishes, plus simulator-only ground truth."""

    time_s: float
    image: np.ndarray                      # (H, W, 3) uint8 rgb
    tool_position: np.ndarray              # measured gripper pose
    tool_orientation: np.ndarray           # quaternion x, y, z, w
    command_position: np.ndarray           # commanded gripper pose
    command_orientation: np.ndarray
    joint_positions: np.ndarray            # (7,) the arm's measured joint angles, radians
    command_joints: np.ndarray             # (7,) the joint targets its servos track (the command's IK)
    object_positions: np.ndarray           # (num_objects, 3), ground truth, not recorded
    visible_pixels: dict[int, int]         # body id -> pixels in view, ground truth, not recorded


def object_file(index: int, suffix: str) -> str:
    """Object ``index``'s file of this suffix (".urdf", ".obj"), relative to pybullet_data."""
    return f"random_urdfs/{index:03d}/{index:03d}{suffix}"


@functools.cache
def mesh_is_finite(index: int) -> bool:
    """Whether every vertex of random_urdfs/``index`` is a finite number.

    Mesh 168 of pybullet_data (3.2.7) has NaN for every vertex: loaded, it is an invisible body
    without a collision hull, whose bounding box PyBullet answers with whatever its memory held
    (1e161 m in one process, NaN in the next), so that its inertia and drawn centre of mass are
    garbage and the recording depends on the process it ran in.
    """
    path = Path(pybullet_data.getDataPath()) / object_file(index, ".obj")
    vertices = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return bool(vertices) and bool(np.isfinite(np.asarray(vertices, dtype=float)).all())


def draw_objects(rng: np.random.Generator, objects: str, count: int) -> list[int]:
    """``count`` different mesh indices of set ``objects``, every one of them finite.

    A broken mesh drawn is replaced by a draw among the set's unused meshes, so that the scenes
    without one draw exactly what they drew before the check existed (their bags are unchanged).
    """
    pool = OBJECT_SETS[objects]
    indices = [int(i) for i in rng.choice(pool, size=count, replace=False)]
    for n in range(count):
        while not mesh_is_finite(indices[n]):
            indices[n] = int(rng.choice([i for i in pool if i not in indices]))
    return indices


def draw_mass_and_friction(rng: np.random.Generator) -> tuple[float, float]:
    """One object's hidden mass (kg, log-uniform) and lateral friction (uniform) in the random ranges."""
    return float(np.exp(rng.uniform(*np.log(RANDOM_MASS_KG)))), float(rng.uniform(*RANDOM_FRICTION))


def box_inertia(mass: float, size: np.ndarray) -> list[float]:
    """The principal moments of inertia of a solid box of this mass and size (x, y, z)."""
    x, y, z = np.square(size)
    return list(mass / 12.0 * np.array([y + z, x + z, x + y]))


class PushScene:
    """One bin of objects and the arm, advanced in 10 Hz frames."""

    def __init__(self, seed: int, options: SceneOptions):
        self.check_options(options)
        self.rng = np.random.default_rng(seed)
        self.options = options
        self.physics_steps = 0  # the scene clock, exact: time_s = physics_steps / PHYSICS_HZ
        with silenced_c_output():
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        client = self.client
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        client.setGravity(0, 0, -9.81)
        client.setTimeStep(1.0 / PHYSICS_HZ)
        self.plane = client.loadURDF("plane.urdf")
        self.tray = client.loadURDF("tray/traybox.urdf", [*TRAY_CENTER, 0.0], useFixedBase=True)
        self.arm = client.loadURDF("kuka_iiwa/model.urdf", [0.0, 0.0, 0.0], useFixedBase=True)
        self.home_joints = [0.0, 0.4, 0.0, -1.6, 0.0, 1.1, 0.0]
        for joint, angle in enumerate(self.home_joints):
            client.resetJointState(self.arm, joint, angle)
        self._randomise_appearance()
        self.object_ids = self._drop_objects()
        self.command_position = RETRACT_POSITION.copy()
        self.command_orientation = np.array(client.getQuaternionFromEuler(DOWN))
        self._move_to(RETRACT_POSITION, seconds=0.5)
        self._settle()
        self.return_escaped_objects()

    @staticmethod
    def check_options(options: SceneOptions) -> None:
        if options.objects not in OBJECT_SETS:
            raise InputError(f"objects must be one of {list(OBJECT_SETS)}, got {options.objects!r}")
        if not 1 <= options.num_objects <= 30:
            raise InputError(f"num_objects must be in [1, 30], got {options.num_objects}")
        if options.physics not in PHYSICS:
            raise InputError(f"physics must be one of {list(PHYSICS)}, got {options.physics!r}")

    def close(self) -> None:
        self.client.disconnect()

    # -- set-up ------------------------------------------------------------------------------
    def _randomise_appearance(self) -> None:
        rng, client = self.rng, self.client
        floor = rng.uniform(0.25, 0.8, size=3)
        client.changeVisualShape(self.plane, -1, rgbaColor=[*floor, 1.0])
        tray = rng.uniform(0.3, 0.9, size=3)
        client.changeVisualShape(self.tray, -1, rgbaColor=[*tray, 1.0])
        arm = rng.uniform(0.55, 0.95) * np.ones(3) + rng.uniform(-0.05, 0.05, size=3)
        for link in range(-1, ARM_LINKS):
            client.changeVisualShape(self.arm, link, rgbaColor=[*arm.clip(0, 1), 1.0])
        azimuth = rng.uniform(0, 2 * math.pi)
        self.light = {
            "lightDirection": [math.cos(azimuth), math.sin(azimuth), rng.uniform(1.0, 2.5)],
            "lightColor": list(rng.uniform(0.8, 1.0, size=3)),
            "lightAmbientCoeff": float(rng.uniform(0.4, 0.7)),
            "lightDiffuseCoeff": float(rng.uniform(0.3, 0.6)),
            "lightSpecularCoeff": float(rng.uniform(0.0, 0.2)),
            "shadow": 1,
        }

    def _drop_objects(self) -> list[int]:
        rng, client = self.rng, self.client
        indices = draw_objects(rng, self.options.objects, self.options.num_objects)
        ids = []
        self.meshes: dict[int, tuple[str, float]] = {}  # body -> (mesh file, scale), for draw_hidden_physics
        for n, index in enumerate(indices):
            xy = TRAY_CENTER + rng.uniform(-0.65, 0.65, size=2) * TRAY_INNER_HALF
            yaw = rng.uniform(0, 2 * math.pi)
            scale = rng.uniform(1.4, 2.0)  # random_urdfs are 9-12 cm across at scale 1 (10th-90th percentile)
            body = client.loadURDF(object_file(index, ".urdf"),
                                   [*xy, 0.04 + 0.03 * n], client.getQuaternionFromEuler([0, 0, yaw]),
                                   globalScaling=scale)
            mass = float(rng.uniform(0.05, 0.4))
            low, high = client.getAABB(body)
            size = np.subtract(high, low)
            # The meshes ship with a unit inertia; give each a box-like one of its own size.
            client.changeDynamics(body, -1, mass=mass, localInertiaDiagonal=box_inertia(mass, size),
                                  lateralFriction=float(rng.uniform(0.3, 1.0)),
                                  spinningFriction=0.001, rollingFriction=0.0005)
            colour = rng.uniform(0.05, 1.0, size=3)
            client.changeVisualShape(body, -1, rgbaColor=[*colour, 1.0])
            self.meshes[body] = (object_file(index, ".obj"), MESH_SCALE * scale)
            ids.append(body)
        return ids

    def draw_hidden_physics(self, rng: np.random.Generator, com_fraction: float = RANDOM_COM_FRACTION
                            ) -> list[HiddenPhysics]:
        """New mass, friction and centre of mass for every object, where it lies, then let the objects
        come to rest (a moved centre of mass rolls a rounded one over), outside any recording. The centre
        of mass moves by up to ``com_fraction`` of the object's half-size on each axis, never above the
        mesh's origin.

        PyBullet cannot move a body's centre of mass once it exists, so each object is built again from
        its mesh (``createMultiBody``, the same convex collision hull loadURDF builds) with its inertial
        frame moved, its mesh frame where it was.
        """
        client = self.client
        drawn = []
        for n, body in enumerate(self.object_ids):
            mesh, scale = self.meshes.pop(body)
            com, orientation = client.getBasePositionAndOrientation(body)
            old_offset = client.getDynamicsInfo(body, -1)[3]
            rotation = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
            mesh_origin = np.asarray(com) - rotation @ np.asarray(old_offset)
            low, high = client.getAABB(body)
            half = np.subtract(high, low) / 2
            mass, friction = draw_mass_and_friction(rng)
            physics = HiddenPhysics(mass, friction, tuple(
                float(v) for v in rng.uniform((-1, -1, -1), (1, 1, 0)) * com_fraction * half))
            colour = client.getVisualShapeData(body)[0][7]
            client.removeBody(body)
            shape = {"shapeType": pybullet.GEOM_MESH, "fileName": mesh, "meshScale": [scale] * 3}
            rebuilt = client.createMultiBody(
                physics.mass_kg, client.createCollisionShape(**shape),
                client.createVisualShape(**shape, rgbaColor=colour), basePosition=mesh_origin.tolist(),
                baseOrientation=orientation, baseInertialFramePosition=list(physics.com_offset_m))
            client.changeDynamics(rebuilt, -1, localInertiaDiagonal=box_inertia(physics.mass_kg, 2 * half),
                                  lateralFriction=physics.friction,
                                  spinningFriction=0.001, rollingFriction=0.0005)
            self.object_ids[n] = rebuilt
            self.meshes[rebuilt] = (mesh, scale)
            drawn.append(physics)
        self._settle()
        return drawn

    def redraw_mass_and_friction(self, rng: np.random.Generator) -> list[HiddenPhysics]:
        """New mass and friction for every object from ``draw_hidden_physics``'s ranges, at once and in place:
        nothing moves and nothing in the image changes, so a push played on from here is another future of
        the same past. The centre of mass stays (moving it needs a rebuilt body, and a moved one tips a
        resting object over before anything touches it, which no recording shows)."""
        client = self.client
        drawn = []
        for body in self.object_ids:
            low, high = client.getAABB(body)
            physics = HiddenPhysics(*draw_mass_and_friction(rng), tuple(client.getDynamicsInfo(body, -1)[3]))
            client.changeDynamics(body, -1, mass=physics.mass_kg, lateralFriction=physics.friction,
                                  localInertiaDiagonal=box_inertia(physics.mass_kg, np.subtract(high, low)))
            drawn.append(physics)
        return drawn

    def _in_bin(self, body: int) -> bool:
        position = np.array(self.client.getBasePositionAndOrientation(body)[0])
        return bool(np.abs(position[:2] - TRAY_CENTER).max() < TRAY_INNER_HALF + 0.03 and -0.01 < position[2] < 0.2)

    def return_escaped_objects(self) -> int:
        """Put objects that left the bin back at a random place inside, as an operator would."""
        escaped = [b for b in self.object_ids if not self._in_bin(b)]
        for body in escaped:
            xy = TRAY_CENTER + self.rng.uniform(-0.6, 0.6, size=2) * TRAY_INNER_HALF
            orientation = self.client.getQuaternionFromEuler([0, 0, self.rng.uniform(0, 2 * math.pi)])
            self.client.resetBasePositionAndOrientation(body, [*xy, 0.12], orientation)
            self.client.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        if escaped:
            self._settle()
        return len(escaped)

    def _settle(self, max_seconds: float = 3.0) -> None:
        """Step until the objects rest (or time runs out), outside any recording."""
        for _ in range(int(max_seconds * FRAME_RATE_HZ)):
            self._physics(SUBSTEPS)
            speeds = [np.linalg.norm(self.client.getBaseVelocity(b)[0]) for b in self.object_ids]
            if max(speeds, default=0.0) < 1e-3:
                break

    # -- control -----------------------------------------------------------------------------
    def _physics(self, steps: int) -> None:
        """Advance the world; the scene clock counts every physics step, recorded or not."""
        for _ in range(steps):
            self.client.stepSimulation()
        self.physics_steps += steps

    def _command(self, position: np.ndarray) -> None:
        """Impedance-like task-space command: IK to joint targets, tracked by position servos."""
        self.command_position = np.asarray(position, dtype=float)
        joints = self.client.calculateInverseKinematics(
            self.arm, TOOL_LINK, self.command_position.tolist(), self.command_orientation.tolist(),
            lowerLimits=[-2.9, -2.0, -2.9, -2.0, -2.9, -2.0, -3.0],
            upperLimits=[2.9, 2.0, 2.9, 2.0, 2.9, 2.0, 3.0],
            jointRanges=[5.8, 4.0, 5.8, 4.0, 5.8, 4.0, 6.0], restPoses=self.home_joints,
            maxNumIterations=60)
        self.command_joints = np.array(joints[:ARM_LINKS], dtype=float)
        for joint, target in enumerate(joints):
            # A joint speed limit keeps contacts gentle, like a real arm's safety limits.
            self.client.setJointMotorControl2(self.arm, joint, pybullet.POSITION_CONTROL, targetPosition=target,
                                              force=300.0, positionGain=0.08, maxVelocity=2.0)

    def _move_to(self, position: np.ndarray, seconds: float) -> None:
        """Move without recording (e.g. out of view between motions)."""
        start = self.command_position.copy()
        frames = max(1, int(seconds * FRAME_RATE_HZ))
        for i in range(1, frames + 1):
            self._command(start + (np.asarray(position) - start) * i / frames)
            self._physics(SUBSTEPS)

    def approach(self, position: np.ndarray, seconds: float = 1.2) -> None:
        """Come into view over the next motion's start, and let the arm settle there (not recorded)."""
        self._move_to(position, seconds)
        self._move_to(position, 0.3)

    def record(self, waypoints: np.ndarray) -> list[Frame]:
        """Command one waypoint per 10 Hz frame; each frame is observed before its command runs."""
        frames = []
        for waypoint in waypoints:
            self._command(waypoint)
            frames.append(self.observe())
            self._physics(SUBSTEPS)
        return frames

    def step(self, position: np.ndarray) -> None:
        """Command a tool position and run one 10 Hz frame of physics (live control)."""
        self._command(position)
        self._physics(SUBSTEPS)

    def observe(self) -> Frame:
        client, camera = self.client, self.options.camera
        view = client.computeViewMatrix(camera.eye, camera.target, [0, 0, 1])
        projection = client.computeProjectionMatrixFOV(camera.fov_deg, camera.width / camera.height,
                                                       camera.near, camera.far)
        _, _, rgba, _, segmentation = client.getCameraImage(
            camera.width, camera.height, view, projection, renderer=pybullet.ER_TINY_RENDERER, **self.light)
        image = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3].copy()
        bodies, counts = np.unique(np.asarray(segmentation).reshape(-1) & ((1 << 24) - 1), return_counts=True)
        tool = client.getLinkState(self.arm, TOOL_LINK, computeForwardKinematics=True)
        return Frame(
            time_s=self.physics_steps / PHYSICS_HZ, image=image,
            tool_position=np.array(tool[4]), tool_orientation=np.array(tool[5]),
            command_position=self.command_position.copy(), command_orientation=self.command_orientation.copy(),
            joint_positions=np.array([state[0] for state in client.getJointStates(self.arm, range(ARM_LINKS))]),
            command_joints=self.command_joints.copy(),
            object_positions=np.array([client.getBasePositionAndOrientation(b)[0] for b in self.object_ids]),
            visible_pixels={int(b): int(c) for b, c in zip(bodies, counts, strict=True)})

    def retract(self) -> None:
        """Leave the camera's view and let the objects come to rest."""
        self._move_to(self.command_position + np.array([0.0, 0.0, HOVER_HEIGHT]), seconds=0.4)
        self._move_to(RETRACT_POSITION, seconds=0.8)
        self._settle(max_seconds=1.0)
        self.return_escaped_objects()
