"""A pushing task in the simulated bin: move one object to a goal point.

The scene is the data-collection scene of ``scene.py``; the task picks an object
near the middle, a goal point 8-12 cm away inside the bin, and brings the tool
down (unrecorded, as before a recorded push) at push height a few centimetres
behind the object, on the side away from the goal. The designated and goal
pixels come from ground truth (the object's centre and the goal point projected
into the camera), standing in for a tracker. Used by ``vidpred plan-demo`` and by
the ``sim_robot`` node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.options import check, option
from vidpred_ros.sim.camera import CameraSetup
from vidpred_ros.sim.scene import (
    OBJECT_SETS,
    PHYSICS,
    PUSH_HEIGHT,
    TRAY_CENTER,
    TRAY_INNER_HALF,
    Frame,
    PushScene,
    SceneOptions,
)

#: Where a planner may move the tool: the bin's inside, less a margin (x, y in metres).
WORKSPACE_LOW = tuple(float(v) for v in TRAY_CENTER - 0.85 * TRAY_INNER_HALF)
WORKSPACE_HIGH = tuple(float(v) for v in TRAY_CENTER + 0.85 * TRAY_INNER_HALF)
HIGH_ABOVE = 0.40


class UnusableScene(InputError):
    """This seed's scene has no clean push set-up; callers that need many tasks try the next seed."""


@dataclass(frozen=True)
class PushTaskOptions:
    objects: str = option("novel", "object set", choices=tuple(OBJECT_SETS))
    num_objects: int = option(3, "objects in the bin", low=1)
    goal_distance: tuple[float, ...] = option((0.08, 0.12), "range of the goal's distance from the object (m)",
                                              above=0.0, length=2)
    start_gap: float = option(0.06, "the tool starts this far beyond the object's outline, away from the goal (m; "
                                    "the wrist is ~4 cm in radius)", above=0.0)
    camera: CameraSetup = field(default_factory=CameraSetup)
    physics: str = option("scene", "scene, or random: each object's mass, friction and centre of mass drawn anew "
                                   "(sim.scene.draw_hidden_physics)", choices=PHYSICS)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class SimRobotOptions:
    """The sim_robot node's own parameter (its task's are ``PushTaskOptions``)."""

    seed: int = option(0, "first scene seed; seeds without a clean set-up are skipped", low=0)
    camera_eye: tuple[float, ...] = option(CameraSetup.eye, "where the camera is (m, base frame): another "
                                           "robot's view of the same bin", length=3)
    camera_target: tuple[float, ...] = option(CameraSetup.target, "the point it looks at (m)", length=3)

    def __post_init__(self) -> None:
        check(self)


class PushTask:
    """One scene, one object to push, the tool ready behind it."""

    def __init__(self, seed: int, options: PushTaskOptions = PushTaskOptions()):
        self.seed, self.options = seed, options
        self.scene = PushScene(seed, SceneOptions(options.objects, options.num_objects, options.camera,
                                                  options.physics))
        try:
            if options.physics == "random":  # its own generator: the objects and the set-up stay the seed's
                self.physics = self.scene.draw_hidden_physics(np.random.default_rng([seed, 1]))
            self.target, self.goal, start = self._choose(self.scene.rng)
            chosen = self.object_position()
            # Over the start from high up, then straight down, so no link sweeps through the objects.
            self.scene.approach(np.array([*start, HIGH_ABOVE]))
            self.scene.approach(np.array([*start, PUSH_HEIGHT]), seconds=1.0)
            tool = self.observe().tool_position
            moved = np.linalg.norm(self.object_position()[:2] - chosen[:2])
            if abs(tool[2] - PUSH_HEIGHT) > 0.015 or moved > 0.01:
                raise UnusableScene(f"scene seed {seed}: coming down, the tool hit an object (it stopped at z = "
                                    f"{tool[2]:.3f} m, the target moved {moved:.3f} m); use another seed")
        except BaseException:
            self.scene.close()
            raise
        self.initial_distance = self.distance_to_goal()

    def _choose(self, rng: np.random.Generator) -> tuple[int, np.ndarray, np.ndarray]:
        """An object, a goal point and a tool start that fit in the bin and clear of the other objects."""
        positions = {b: self.object_position(b) for b in self.scene.object_ids}
        outlines = {b: self._outline(b) for b in self.scene.object_ids}
        visible = self.scene.observe().visible_pixels
        candidates = [b for b, p in positions.items()
                      if np.abs(p[:2] - TRAY_CENTER).max() < 0.55 * TRAY_INNER_HALF and visible.get(b, 0) >= 20]
        gap = self.options.start_gap
        for _ in range(200):
            if not candidates:
                break
            body = candidates[int(rng.integers(len(candidates)))]
            angle = rng.uniform(0, 2 * math.pi)
            direction = np.array([math.cos(angle), math.sin(angle)])
            xy = positions[body][:2]
            goal = xy + direction * rng.uniform(*self.options.goal_distance)
            behind = float(np.max((xy - outlines[body]) @ direction))  # the object's extent away from the goal
            start = xy - direction * (behind + gap)
            clear = all(np.linalg.norm(outlines[b] - start, axis=1).min() > gap
                        for b in self.scene.object_ids if b != body)
            if (clear and np.abs(goal - TRAY_CENTER).max() < 0.75 * TRAY_INNER_HALF
                    and np.abs(start - TRAY_CENTER).max() < 0.85 * TRAY_INNER_HALF):
                return body, np.array([*goal, positions[body][2]]), start
        raise UnusableScene(f"scene gives no object that can be pushed to a goal inside the bin; "
                         f"try another seed or more objects (num_objects={self.options.num_objects})")

    def _outline(self, body: int) -> np.ndarray:
        """(V, 2) the object's mesh vertices in the bin's plane (its bounding box is far too loose)."""
        client = self.scene.client
        _, vertices = client.getMeshData(body, -1)
        position, orientation = client.getBasePositionAndOrientation(body)
        rotation = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        return (np.asarray(vertices) @ rotation.T + position)[:, :2]

    def close(self) -> None:
        self.scene.close()

    def observe(self) -> Frame:
        return self.scene.observe()

    def step(self, position: np.ndarray) -> None:
        """Track a commanded tool position for one 10 Hz frame, held inside the bin above push height
        (the robot's safety box, whatever a planner asks); the tool stays pointing down."""
        xy = np.clip(np.asarray(position[:2], dtype=float), WORKSPACE_LOW, WORKSPACE_HIGH)
        z = float(np.clip(position[2], PUSH_HEIGHT, HIGH_ABOVE))
        self.scene.step(np.array([*xy, z]))

    @property
    def command_position(self) -> np.ndarray:
        return self.scene.command_position.copy()

    @property
    def command_orientation(self) -> np.ndarray:
        return self.scene.command_orientation.copy()

    def object_position(self, body: int | None = None) -> np.ndarray:
        """Ground truth: the origin of the object's mesh (inside it)."""
        return np.array(self.scene.client.getBasePositionAndOrientation(self.target if body is None else body)[0])

    def distance_to_goal(self) -> float:
        """Ground truth: metres from the object's centre to the goal point, in the bin's plane."""
        return float(np.linalg.norm(self.object_position()[:2] - self.goal[:2]))

    def pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """(1, 2) designated pixel (the object now) and (1, 2) goal pixel, (u, v) in the camera image."""
        camera = self.options.camera
        return camera.project(self.object_position()[None]), camera.project(self.goal[None])


def first_usable_task(first_seed: int, options: PushTaskOptions = PushTaskOptions(), attempts: int = 50) -> PushTask:
    """The task of the first seed from ``first_seed`` on that has a clean set-up (its ``seed`` says which)."""
    for seed in range(first_seed, first_seed + attempts):
        try:
            return PushTask(seed, options)
        except UnusableScene:
            continue
    raise UnusableScene(f"no clean push set-up among seeds {first_seed}..{first_seed + attempts - 1}")
