"""A goal as a request states it, in camera terms, and the same goal in the model's image."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.robot.preprocess import camera_to_model_pixels, crop_and_resize
from vidpred_ros.serve.costs import Goal
from vidpred_ros.serve.fields import numbers


@dataclass(frozen=True)
class CameraGoal:
    """A goal as a request states it, in camera terms: flat (u, v) pairs, a camera-sized RGB goal image.

    ``parse`` checks what the request alone can tell; ``in_model`` then needs the
    camera's image size, so it comes after the context (a bad request gets its own
    error whatever the sensors do).
    """

    designated_pixels: np.ndarray   # (D, 2) camera pixels
    goal_pixels: np.ndarray         # (D, 2)
    goal_image: np.ndarray | None   # (H, W, 3) uint8
    step_weights: np.ndarray        # (T,) or empty

    @classmethod
    def parse(cls, designated_pixels, goal_pixels, goal_image: np.ndarray | None, step_weights,
              max_pixels: int | None = None) -> "CameraGoal | None":
        """The goal, None if the request has none, or InputError naming the field."""
        designated_pixels, goal_pixels = numbers("designated_pixels", designated_pixels, 1), \
            numbers("goal_pixels", goal_pixels, 1)
        step_weights = numbers("step_weights", step_weights, 1)
        for name, values in (("designated_pixels", designated_pixels), ("goal_pixels", goal_pixels)):
            if len(values) % 2:
                raise InputError(f"{name} has {len(values)} values; it must hold (u, v) pairs")
        if not len(designated_pixels) and not len(goal_pixels) and goal_image is None:
            if len(step_weights):
                raise InputError("step_weights were given without a goal (designated_pixels or goal_image)")
            return None
        if max_pixels is not None and len(designated_pixels) // 2 > max_pixels:
            raise InputError(f"{len(designated_pixels) // 2} designated pixels exceed the limit "
                             f"max_designated_pixels={max_pixels}")
        return cls(designated_pixels.reshape(-1, 2), goal_pixels.reshape(-1, 2), goal_image, step_weights)

    def in_model(self, camera_size: tuple[int, int], image_size: int, clip: bool = False) -> Goal:
        """The goal in the model's image. Pixels must lie in the camera image. The model sees the camera's
        centre crop; ``clip`` moves designated pixels beside it onto its border (plan-demo's ground truth can
        fall just outside), otherwise the goal's validation refuses them."""
        width, height = camera_size
        if width <= 0 or height <= 0:
            raise InputError(f"the camera image is {width}x{height}: no goal can be placed in it")
        pixels = len(self.designated_pixels) or len(self.goal_pixels)

        def to_model(name: str, pairs: np.ndarray) -> np.ndarray | None:
            outside = (pairs < -0.5) | (pairs > np.array([width, height]) - 0.5)
            if outside.any():
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise InputError(f"{name}[{row}] = {pairs[row].tolist()} lies outside the {width}x{height} camera "
                                 f"image")
            return camera_to_model_pixels(pairs, width, height, image_size) if len(pairs) else None

        designated = to_model("designated_pixels", self.designated_pixels) if pixels else None
        if clip and designated is not None:
            designated = np.clip(designated, 0, image_size - 1)
        image = self.goal_image
        if image is not None and tuple(image.shape[:2]) != (height, width):
            raise InputError(f"goal_image is {image.shape[1]}x{image.shape[0]}, the camera's images are "
                             f"{width}x{height}")
        return Goal(designated_pixels=designated,
                    goal_pixels=to_model("goal_pixels", self.goal_pixels) if pixels else None,
                    goal_image=None if image is None else crop_and_resize(image, image_size),
                    step_weights=self.step_weights.astype(np.float32) if len(self.step_weights) else None)


def camera_goal(designated_pixels, goal_pixels, goal_image: np.ndarray | None, step_weights,
                camera_size: tuple[int, int], image_size: int, clip: bool = False) -> Goal | None:
    """``CameraGoal.parse`` then ``in_model``, for callers that know the camera already."""
    goal = CameraGoal.parse(designated_pixels, goal_pixels, goal_image, step_weights)
    return None if goal is None else goal.in_model(camera_size, image_size, clip)
