"""The simulated camera: a pinhole looking into the bin, its projection and its CameraInfo.

``PushScene`` renders with it, the recorder and the sim_robot node publish its
intrinsics, and the pushing task projects ground truth into its pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraSetup:
    """Pinhole camera looking into the bin from the far side, opposite the arm."""

    width: int = 160
    height: int = 128
    fov_deg: float = 50.0
    eye: tuple[float, float, float] = (0.86, 0.0, 0.88)
    target: tuple[float, float, float] = (0.56, 0.0, 0.0)
    near: float = 0.05
    far: float = 3.0

    def intrinsics(self) -> np.ndarray:
        """3x3 K of this projection: square pixels, centred principal point."""
        fy = (self.height / 2) / math.tan(math.radians(self.fov_deg) / 2)
        return np.array([[fy, 0.0, self.width / 2], [0.0, fy, self.height / 2], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points to (..., 2) pixels (u, v) of the rendered image, pixel centres at integers.

        The same look-at view (up = +z) and vertical field of view that ``observe``
        renders with; row 0 is the top of the image.
        """
        eye, target = np.asarray(self.eye), np.asarray(self.target)
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        offset = np.asarray(points, dtype=float) - eye
        depth = offset @ forward
        focal = self.intrinsics()[1, 1]
        u = self.width / 2 - 0.5 + focal * (offset @ right) / depth
        v = self.height / 2 - 0.5 - focal * (offset @ up) / depth
        return np.stack([u, v], axis=-1)


def camera_info_fields(camera: CameraSetup) -> dict[str, Any]:
    """sensor_msgs/CameraInfo fields of the simulated pinhole camera (for bags and the live node)."""
    k = camera.intrinsics()
    return {"height": camera.height, "width": camera.width, "distortion_model": "plumb_bob", "d": np.zeros(5),
            "k": k.reshape(-1), "r": np.eye(3).reshape(-1), "p": np.hstack([k, np.zeros((3, 1))]).reshape(-1)}
