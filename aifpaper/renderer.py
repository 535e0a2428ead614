"""What draws the camera image of the worlds: one `Renderer` protocol, two renderers, one default.

A renderer is a callable

    fn(pos, pitch, yaw, radius, color, background, cam, out) -> image

pos (n, K, 3) float64 world units, pitch and yaw (n,) float64 degrees, radius (K,) float64 world units, color
(K, 3) float32 in [0, 1], background a gray level in [0, 1], cam the CameraConfig, out None or an (n, 3, H, W)
float32 tensor to write into; it returns the (n, 3, H, W) float32 images in [0, 1], flat colours (docs/model.md,
World). `aifpaper.worlds.Worlds` calls it once per group of worlds with equal balls and background.

- "torch" (TorchRenderer, the default): aifpaper.render.render, rays cast in torch against the tessellated
  spheres TinyRenderer draws, batched over worlds, on any device.
- "pybullet" (PybulletRenderer): pybullet's TinyRenderer, one world at a time on the CPU: the reference the
  torch renderer is tested against, and what dataset collection always uses.

Any other callable with this signature is a renderer too; an attribute ``per_world = True`` tells Worlds that
it draws world by world, so that on the CPU it is called only for the worlds whose sensors refresh.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
from collections.abc import Callable
from typing import Literal, Protocol

import numpy as np
import torch

from . import camera as C

RendererName = Literal["torch", "pybullet"]
RENDERERS: tuple[RendererName, ...] = ("torch", "pybullet")
"""The renderers by name."""
DEFAULT: RendererName = "torch"
"""The renderer of a SceneConfig that names none: trials, sweeps and the environment draw with it."""


class Renderer(Protocol):
    """The camera image of n worlds (module docstring)."""

    def __call__(self, pos: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor, radius: torch.Tensor,
                 color: torch.Tensor, background: float, cam: C.CameraConfig,
                 out: torch.Tensor | None) -> torch.Tensor: ...  # fmt: skip


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout/stderr (pybullet prints a banner and warnings straight to the descriptors)."""
    libc = ctypes.CDLL(None)
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        libc.fflush(None)
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


@functools.cache
def pybullet():
    """pybullet, imported once and quietly (only a pybullet renderer needs it)."""
    with quiet_stdout():
        import pybullet

    return pybullet


class TorchRenderer:
    """aifpaper.render.render as a Renderer: every world of a call in one batch, on the tensors' device."""

    per_world = False

    def __call__(self, pos, pitch, yaw, radius, color, background, cam, out):
        from .render import render

        return render(pos, pitch, yaw, radius, color, background, cam, out, validate=False)  # validated scenes

    def close(self) -> None:
        pass


class _Stage:
    """One pybullet DIRECT connection holding K ball bodies of fixed radii and colours."""

    def __init__(self, radius: tuple[float, ...], color: tuple[tuple[float, ...], ...], background: float,
                 cam: C.CameraConfig):  # fmt: skip
        pb = pybullet()
        with quiet_stdout():
            self.cid = pb.connect(pb.DIRECT)
        self.bodies = []
        for r, rgb in zip(radius, color):
            vs = pb.createVisualShape(pb.GEOM_SPHERE, radius=r, rgbaColor=[*rgb, 1.0], physicsClientId=self.cid)
            self.bodies.append(pb.createMultiBody(0, -1, vs, basePosition=[0.0, 0.0, 0.0], physicsClientId=self.cid))
        # the balls' colours as a channel-first lookup table indexed by pybullet's segmentation value + 1
        self.lut = np.full((3, max(self.bodies) + 2), background, dtype=np.float32)
        for body, rgb in zip(self.bodies, color):
            self.lut[:, body + 1] = rgb
        n, fa = 0.01, 100.0
        t = 1.0 / math.tan(cam.fov_rad / 2.0)
        # column-major OpenGL projection; the off-axis terms move TinyRenderer's samples onto pixel centres
        self.glproj = [t, 0, 0, 0, 0, t * cam.width / cam.height, 0, 0, 1.0 / cam.width, 1.0 / cam.height,
                       -(fa + n) / (fa - n), -1, 0, 0, -2 * fa * n / (fa - n), 0]  # fmt: skip

    def draw(self, pos: np.ndarray, pitch: float, yaw: float, cam: C.CameraConfig) -> np.ndarray:
        """One frame (3, H, W) float32 of balls at pos (K, 3), the camera at (pitch, yaw) degrees."""
        pb = pybullet()
        for body, p in zip(self.bodies, pos):
            pb.resetBasePositionAndOrientation(body, p.tolist(), [0, 0, 0, 1], physicsClientId=self.cid)
        R = C.rotation(pitch, yaw)
        eye = np.asarray(cam.position, dtype=np.float64)
        view = pb.computeViewMatrix(eye.tolist(), (eye + R[:, 0]).tolist(), R[:, 2].tolist())
        _, _, _, _, seg = pb.getCameraImage(cam.width, cam.height, view, self.glproj, renderer=pb.ER_TINY_RENDERER,
                                            shadow=0, lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0,
                                            lightSpecularCoeff=0.0, physicsClientId=self.cid)  # fmt: skip
        seg = np.asarray(seg).reshape(cam.height, cam.width)  # body id, -1 for the background
        return np.take(self.lut, seg + 1, axis=1)  # (3, H, W) float32, C-contiguous

    def close(self) -> None:
        with contextlib.suppress(Exception):
            pybullet().disconnect(physicsClientId=self.cid)


class PybulletRenderer:
    """pybullet's TinyRenderer as a Renderer: one DIRECT connection per (balls, background, camera), kept
    until close(), each world drawn alone on the CPU (the result moves to the tensors' device)."""

    per_world = True

    def __init__(self):
        self._stages: dict[tuple, _Stage] = {}

    def __call__(self, pos, pitch, yaw, radius, color, background, cam, out):
        key = (tuple(radius.tolist()), tuple(map(tuple, color.tolist())), float(background), cam)
        if key not in self._stages:
            self._stages[key] = _Stage(*key)
        stage = self._stages[key]
        p, a, b = pos.cpu().numpy(), pitch.cpu().numpy(), yaw.cpu().numpy()
        image = np.stack([stage.draw(p[w], float(a[w]), float(b[w]), cam) for w in range(len(p))])
        image = torch.from_numpy(image).to(pos.device)
        if out is None:
            return image
        out.copy_(image)
        return out

    def close(self) -> None:
        for stage in self._stages.values():
            stage.close()
        self._stages.clear()

    def __del__(self):
        self.close()


def get(renderer: RendererName | Callable) -> Callable:
    """A Renderer: a new one of that name, or the callable itself. ValueError for anything else."""
    if callable(renderer):
        return renderer
    if renderer == "torch":
        return TorchRenderer()
    if renderer == "pybullet":
        return PybulletRenderer()
    raise ValueError(f"renderer = {renderer!r}; valid: {', '.join(map(repr, RENDERERS))} or a callable")


__all__ = ["DEFAULT", "RENDERERS", "PybulletRenderer", "Renderer", "RendererName", "TorchRenderer", "get"]
