"""The pinhole camera of the thesis (docs/model.md, Camera).

Frames. World: x forward, y left, z up; the camera sits at ``position`` and looks along +x at
pitch = yaw = 0. Camera angles are Euler ZYX with roll 0: R = Rz(yaw) Ry(pitch); positive yaw turns the
view toward +y (left), positive pitch tilts it down. Optical frame: X right, Y down, Z forward.

Pixels. (u, v) with u the column (right) and v the row (down), continuous, origin at the top-left corner
of the image, pixel i covering [i, i + 1). The principal point is the image centre.

Latent units. The VAE's coordinate latents hold z = px / 16 - 1 (for a 32 px image: px / (W/2) - 1).

Every function accepts numpy arrays or torch tensors (and returns the same kind), so the agent can use
them inside its torch step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .plumbing.checks import integer, is_real, number

Array = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera on a pan/tilt mount (thesis §4.1, Gazebo `camera1`)."""

    width: int = 32
    """Image width in pixels (>= 8)."""
    height: int = 32
    """Image height in pixels (>= 8)."""
    fov_rad: float = 1.3963
    """Horizontal field of view in radians (the original's A/config.py value; 80.0 degrees). Valid (0, pi)."""
    position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Camera centre in world coordinates, world units (metres)."""
    clip_px: tuple[float, float] = (-10.0, 42.0)
    """Projections are clipped to [lo, hi] pixels on both axes (decision 2)."""

    def __post_init__(self):
        integer("CameraConfig", "width", self.width, 8)
        integer("CameraConfig", "height", self.height, 8)
        number("CameraConfig", "fov_rad", self.fov_rad, 0.0, math.pi, True, True, unit=" rad (0 to 180 degrees)")
        ok = len(self.position) == 3 and all(is_real(c) for c in self.position)
        if not ok or not all(math.isfinite(float(c)) for c in self.position):
            raise ValueError(f"CameraConfig.position = {self.position!r} must be three finite numbers")
        lo, hi = self.clip_px
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"CameraConfig.clip_px = {self.clip_px!r} must be finite with lo < hi (pixels)")

    @property
    def f(self) -> float:
        """Focal length in pixels: W / (2 tan(fov / 2)); 19.0673 px for the thesis camera."""
        return self.width / (2.0 * math.tan(self.fov_rad / 2.0))

    @property
    def c(self) -> tuple[float, float]:
        """Principal point (u, v) in pixels: the image centre."""
        return self.width / 2.0, self.height / 2.0

    @property
    def fov_deg(self) -> float:
        """Horizontal field of view in degrees."""
        return math.degrees(self.fov_rad)


DEFAULT = CameraConfig()
BEHIND_PX = 1e12  # distance from the principal point, px, at which points behind the camera are placed


def _xp(x):
    return torch if isinstance(x, torch.Tensor) else np


_RAD = math.pi / 180  # math.radians(x) is x * (pi / 180) in C; the constant folds to this double


def trig(pitch_deg, yaw_deg) -> tuple:
    """(cos p, sin p, cos y, sin y) of the camera angles pitch p and yaw y, in degrees.

    Numbers give floats (math: libm), arrays give arrays (numpy: libm, its own SIMD loops pinned off), tensors
    give tensors of their dtype on their device (torch: Sleef on the CPU). libm and Sleef differ in the last bit
    of a few angles in 10^4; each is the same in every ATen build, on every CPU and at every batch position.
    """
    if isinstance(pitch_deg, torch.Tensor):
        ang = torch.deg2rad(torch.stack([pitch_deg, yaw_deg], dim=-1))
        (cp, cy), (sp, sy) = ang.cos().unbind(-1), ang.sin().unbind(-1)
        return cp, sp, cy, sy
    if np.ndim(pitch_deg) == 0 and np.ndim(yaw_deg) == 0:
        p, y = math.radians(pitch_deg), math.radians(yaw_deg)
        return math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    p, y = np.asarray(pitch_deg, dtype=np.float64) * _RAD, np.asarray(yaw_deg, dtype=np.float64) * _RAD
    return np.cos(p), np.sin(p), np.cos(y), np.sin(y)


def rotation(pitch_deg, yaw_deg) -> Array:
    """Camera body -> world rotation R = Rz(yaw) Ry(pitch), angles in degrees (trig): (3, 3) numpy for numbers,
    (..., 3, 3) for arrays (numpy) or tensors (torch, their dtype and device). Its columns are the camera's
    forward, left and up axes in the world frame. The package's one rotation."""
    cp, sp, cy, sy = trig(pitch_deg, yaw_deg)
    xp = _xp(cp)
    if xp is np:  # numbers become 0-d arrays
        cp, sp, cy, sy = np.broadcast_arrays(cp, sp, cy, sy)
    R = xp.stack([cy * cp, -sy, cy * sp, sy * cp, cy, sy * sp, -sp, xp.zeros_like(cp), cp], -1)
    return R.reshape(*cp.shape, 3, 3)


def optical(d: Array, cp, sp, cy, sy) -> tuple[Array, Array, Array]:
    """Optical-frame coordinates (X right, Y down, Z forward) of world vectors d (..., 3) from the camera, for
    the trig terms of its angles (trig; numbers, or arrays that broadcast against d's leading dimensions).

    d @ rotation written out term by term: each product rounded, summed left to right, so that numpy and torch,
    in every build, give the same bits (a matrix product may fuse its multiply-adds, by kernel and CPU).
    """
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    X = dx * sy - dy * cy  # -(d @ R)[1]
    Y = -(dx * (cy * sp) + dy * (sy * sp) + dz * cp)  # -(d @ R)[2]
    Z = dx * (cy * cp) + dy * (sy * cp) - dz * sp  # (d @ R)[0]
    return X, Y, Z


def _optical_of(points, pitch_deg: float, yaw_deg: float, cam: CameraConfig) -> tuple:
    """(X, Y, Z) of world points (..., 3) seen from the camera at (pitch, yaw), float64 numpy."""
    d = np.asarray(points, dtype=np.float64) - np.asarray(cam.position)
    return optical(d, *trig(pitch_deg, yaw_deg))


def to_optical(points: np.ndarray, pitch_deg: float, yaw_deg: float, cam: CameraConfig = DEFAULT) -> np.ndarray:
    """World points (..., 3) -> optical-frame coordinates (..., 3) (X right, Y down, Z forward), world units."""
    return np.stack(_optical_of(points, pitch_deg, yaw_deg, cam), axis=-1)


def root(x: Array) -> Array:
    """The square root by torch's: for tensors and for numpy arrays or numbers alike (as a float64 array), so
    that the package's numpy and torch paths agree bit for bit. torch's CPU root is the same in every ATen build
    and at every batch position, but not always the correctly rounded one that numpy's is (they differ in the
    last bit of about 1 % of values); CUDA's is, so a device may differ there by an ulp."""
    if isinstance(x, torch.Tensor):
        return torch.sqrt(x)
    return torch.sqrt(torch.from_numpy(np.asarray(x, dtype=np.float64))).numpy()


def image_plane(X: Array, Y: Array, Z: Array, cam: CameraConfig = DEFAULT) -> tuple[Array, Array]:
    """Optical-frame coordinates (...) -> (uv (..., 2) px, in_front (...) bool), without the clip; numpy or
    torch in, the same kind out (project_unclipped's second half)."""
    xp = _xp(X)
    in_front = Z > 1e-9
    Zs = xp.where(in_front, Z, 1.0)
    cu, cv = cam.c
    uv = xp.stack([cam.f * X / Zs + cu, cam.f * Y / Zs + cv], -1)
    on_axis = X * X + Y * Y < 1e-24  # |(X, Y)| < 1e-12
    dx, dy = xp.where(on_axis, 1.0, X), xp.where(on_axis, 1.0, Y)
    n = root(dx * dx + dy * dy)
    behind = xp.stack([cu + BEHIND_PX * (dx / n), cv + BEHIND_PX * (dy / n)], -1)
    return xp.where(in_front[..., None], uv, behind), in_front


def project_unclipped(points: np.ndarray, pitch_deg: float, yaw_deg: float, cam: CameraConfig = DEFAULT):
    """World points (..., 3) -> (uv (..., 2) px, in_front (...) bool), without the clip.

    A point behind the camera (optical Z <= 1e-9 world units) has no image; it is sent BEHIND_PX pixels from
    the principal point in the direction of its optical (X, Y), or toward (+u, +v) when it lies on the axis,
    so that after the clip it sits on the border on its own side (at least 26 px from the centre for the
    thesis camera), never mirrored into the image and never at the centre.
    """
    return image_plane(*_optical_of(points, pitch_deg, yaw_deg, cam), cam)


def clip(uv: Array, cam: CameraConfig = DEFAULT) -> Array:
    """Clip pixel coordinates to cam.clip_px (decision 2)."""
    lo, hi = cam.clip_px
    return uv.clamp(lo, hi) if isinstance(uv, torch.Tensor) else np.clip(uv, lo, hi)


def project(points: np.ndarray, pitch_deg: float, yaw_deg: float, cam: CameraConfig = DEFAULT) -> np.ndarray:
    """World points (..., 3) -> clipped pixel coordinates (..., 2) as the original's projection publisher."""
    return clip(project_unclipped(points, pitch_deg, yaw_deg, cam)[0], cam)


def inside(uv, cam: CameraConfig = DEFAULT):
    """True where pixel coordinates uv (..., 2), px, lie inside the image [0, width) x [0, height): numpy or
    torch in, the same kind out. The package's one test of "inside the image"."""
    u, v = uv[..., 0], uv[..., 1]
    return (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)


def visible(points: np.ndarray, pitch_deg: float, yaw_deg: float, cam: CameraConfig = DEFAULT) -> np.ndarray:
    """True where a point is in front of the camera and its projection lies inside the image (...)."""
    uv, in_front = project_unclipped(points, pitch_deg, yaw_deg, cam)
    return in_front & inside(uv, cam)


def atan_deg(x: torch.Tensor, f: float) -> torch.Tensor:
    """degrees(atan2(x, f)) for f > 0, in x's dtype. Computed in float64 and rounded once: ATen's DEFAULT,
    AVX2 and AVX-512 builds run different atan2 codes, whose last float64 bits the rounding to float32 hides,
    so every build gives the same float32 angle."""
    return torch.rad2deg(torch.atan2(x.double(), torch.full_like(x, f, dtype=torch.float64))).to(x.dtype)


def pixels_to_angles(u: Array, v: Array, cam: CameraConfig = DEFAULT) -> tuple[Array, Array]:
    """Pixel position -> (pitch, yaw) in degrees, relative to the optical axis, that would centre it.

    pitch = atan2(v - cv, f), yaw = atan2(-(u - cu), f)  (A/utils.py: pixels_to_angles).
    """
    cu, cv = cam.c
    if isinstance(u, torch.Tensor):
        return atan_deg(v - cv, cam.f), atan_deg(-(u - cu), cam.f)
    return np.rad2deg(np.arctan2(v - cv, cam.f)), np.rad2deg(np.arctan2(-(np.asarray(u) - cu), cam.f))


def angles_to_pixels(pitch_deg: Array, yaw_deg: Array, cam: CameraConfig = DEFAULT) -> tuple[Array, Array]:
    """Inverse of pixels_to_angles: relative (pitch, yaw) in degrees -> (u, v) in pixels."""
    xp = _xp(pitch_deg)
    cu, cv = cam.c
    u = cu - cam.f * xp.tan(xp.deg2rad(yaw_deg))
    v = cv + cam.f * xp.tan(xp.deg2rad(pitch_deg))
    return u, v


def pixels_to_latent(px: Array, cam: CameraConfig = DEFAULT) -> Array:
    """Pixel coordinates (..., 2) as (u, v) -> normalised latent units z = px / (W/2) - 1."""
    return px / (cam.width / 2.0) - 1.0


def latent_to_pixels(z: Array, cam: CameraConfig = DEFAULT) -> Array:
    """Normalised latent units (..., 2) -> pixel coordinates px = (W/2) (z + 1)."""
    return (cam.width / 2.0) * (z + 1.0)
