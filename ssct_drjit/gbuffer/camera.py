"""Pinhole camera of a GBuffer, in Mitsuba's conventions.

View space is Mitsuba's camera space: x left, y up, z forward (right-handed, the
camera looks along +z). Pixel coordinates are continuous, (0, 0) is the top-left
corner of the image and pixel centres sit at (i + 0.5, j + 0.5).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import SSCTError


@dataclass(frozen=True)
class Camera:
    to_world: np.ndarray      # 4x4 camera-to-world (float64); columns: left, up, forward, origin
    fov_x: float              # horizontal field of view, degrees (fov axis 'x')
    near_clip: float          # scene units
    far_clip: float           # scene units
    width: int                # pixels
    height: int               # pixels

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def tan_half_fov_x(self) -> float:
        return math.tan(math.radians(self.fov_x) / 2)

    @property
    def tan_half_fov_y(self) -> float:
        return self.tan_half_fov_x / self.aspect

    @property
    def origin(self) -> np.ndarray:
        return self.to_world[:3, 3]

    @property
    def world_to_view(self) -> np.ndarray:
        return np.linalg.inv(self.to_world)

    def view_to_pixel(self, p: np.ndarray) -> np.ndarray:
        """View-space points (..., 3) -> continuous pixel coordinates (..., 2)."""
        p = np.asarray(p, dtype=np.float64)
        z = p[..., 2]
        u = 0.5 * (1.0 - p[..., 0] / (z * self.tan_half_fov_x))
        v = 0.5 * (1.0 - p[..., 1] / (z * self.tan_half_fov_y))
        return np.stack([u * self.width, v * self.height], axis=-1)

    def pixel_to_view(self, px: np.ndarray, py: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Continuous pixel coordinates and linear depth (view z) -> view-space points (..., 3)."""
        depth = np.asarray(depth, dtype=np.float64)
        x = (1.0 - 2.0 * np.asarray(px, dtype=np.float64) / self.width) * self.tan_half_fov_x
        y = (1.0 - 2.0 * np.asarray(py, dtype=np.float64) / self.height) * self.tan_half_fov_y
        return np.stack([x * depth, y * depth, depth], axis=-1)

    def pixel_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre coordinates (px, py), each HxW."""
        py, px = np.mgrid[0:self.height, 0:self.width].astype(np.float64) + 0.5
        return px, py

    def view_to_world(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        return p @ self.to_world[:3, :3].T + self.to_world[:3, 3]

    def world_to_view_points(self, p: np.ndarray) -> np.ndarray:
        m = self.world_to_view
        return np.asarray(p, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]

    def world_to_view_normals(self, n: np.ndarray) -> np.ndarray:
        """Normals transform with the inverse transpose of world_to_view, i.e. to_world^T."""
        return np.asarray(n, dtype=np.float64) @ self.to_world[:3, :3]

    def to_json(self) -> str:
        return json.dumps({
            "to_world": self.to_world.tolist(), "fov": self.fov_x, "fov_axis": "x",
            "near_clip": self.near_clip, "far_clip": self.far_clip,
            "width": self.width, "height": self.height,
        })

    @classmethod
    def from_json(cls, text: str, where: str = "camera") -> "Camera":
        try:
            d = json.loads(text)
            if d.get("fov_axis", "x") != "x":
                raise ValueError(f"fov_axis {d.get('fov_axis')!r} (only 'x' is written)")
            cam = cls(to_world=np.array(d["to_world"], dtype=np.float64).reshape(4, 4),
                      fov_x=float(d["fov"]), near_clip=float(d["near_clip"]),
                      far_clip=float(d["far_clip"]), width=int(d["width"]),
                      height=int(d["height"]))
        except (ValueError, KeyError, TypeError) as e:
            raise SSCTError(f"{where}: invalid camera JSON ({e})") from None
        if not (0 < cam.fov_x < 180) or cam.width < 1 or cam.height < 1:
            raise SSCTError(f"{where}: camera fov {cam.fov_x} or size "
                            f"{cam.width}x{cam.height} out of range")
        return cam
