"""Batched torch renderer of the thesis world's balls: World's pybullet camera image, without pybullet.

Rays. One ray per pixel centre, (u, v) = (i + 0.5, j + 0.5). World's projection matrix puts TinyRenderer's
samples there (its rasteriser tests integer screen coordinates; the off-axis terms shift them by half a
pixel). Checked over 1,000 random scenes: sampling at the centres reproduces pybullet's frames to 99.9998 %
of pixels; 0.05 px off in u or v, 99.92 % and centroids shifted by 0.05 px; at the corners (i, j), 98.90 %
and 0.47 px. Each ray meets each ball; the nearest hit beyond the near plane wins; the background fills the
rest. Flat colours, as World draws them.

Balls. TinyRenderer does not draw a sphere: pybullet tessellates GEOM_SPHERE with btShapeHull, the convex
hull of the radius-r points along 42 fixed directions (hull_planes), 80 triangles lying 0.934 r to 0.944 r
from the centre, fixed in the ball's frame, which World keeps aligned with the world axes. ``hull=True``
(the default) intersects each ray with exactly that polytope: the frames match pybullet's on all but about
2 pixels in a million (silhouette edges within float rounding), at every radius (0.3, 0.5 and 0.8 tested).
``hull=False`` draws true spheres of radius RADIUS_SCALE * r instead: 99.93 % of pixels identical for the
thesis balls, unbiased, but a round silhouette cannot follow the polygon, whose width (0.934 r to 1.0 r)
changes with the direction it is seen from, so rim pixels differ and a small blob's centroid can move by
0.5 px or more.

Frames and cost. The per-camera constants (rays in the camera body frame, x forward, y left, z up) are cached
per (camera, device, dtype). Each call builds R(pitch, yaw) with torch ops for the whole batch and rotates
the K ball centres into each camera frame, R^T (c - eye), rather than the H W rays into the world: the same
dot products. Only the rays that meet a ball's circumscribed sphere are tested against its 80 planes, in
the world frame where the planes are fixed; no Python loop over B or K. From BOX_RAYS (frame, ball, pixel)
rays on, the line-sphere test, the plane tests and the compositing run on each ball's bounding box of
pixels only (`_boxes`, conservative by a pixel), with the same arithmetic on the same values: the images
are those of the test on every pixel, bit for bit (at K = 2 and B = 64 to 256 the box path takes about 0.6
of its time). One thread, thesis camera, K = 4: about 0.3 ms a frame at B = 1 (pybullet: 0.1 ms), 0.04-0.05
ms a frame at B = 64 or 256 (measured before the boxes).

Compiled. On the CPU, hull=True and float32 images of up to MAX_COMPILED balls are drawn by render.c (built on
first use, as aifpaper.plumbing.native builds and checks every library of the package) after the same torch
code has rotated the centres: the same float32 operations on the same values in the same order, so the same
images bit for bit (tests/test_render.py), in about a quarter of the time at B = 1 and at B = 256.
Without a C compiler the torch code draws them; ``compiled=False`` asks for it. So does
AIFPAPER_NUMERICS=native, under which MKL may fuse the torch code's products into multiply-adds.
"""

from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path

import numpy as np
import torch

from . import camera as C
from . import numerics
from .plumbing import native

RADIUS_SCALE = 0.96
"""Radius of the true sphere drawn by ``hull=False``, as a fraction of the ball's radius.

Fitted against World's pybullet frames (32 x 32 thesis camera), 1,000 seeded scenes per radius: K = 1-4 balls
at x in [2.5, 6], y in [-3, 3], z in [-1.5, 3.5], camera pitch and yaw in [-30, 30] degrees. Pixels identical
(RGB equality) at scales 0.95 / 0.955 / 0.96 / 0.965 / 0.97: radius 0.5 (the thesis) 99.904 / 99.922 /
99.931 / 99.927 / 99.918 %; radius 0.3 99.966 / 99.971 / 99.975 / 99.975 / 99.969 %; radius 0.8 99.755 /
99.803 / 99.825 / 99.820 / 99.790 %. The scale does not depend on the radius (the hull scales with r); the
mean area difference changes sign between 0.96 and 0.965 at every radius (0.9635 matches the areas and
agrees as 0.96 does, within 0.001 %). It does depend on the view: the hull's silhouette has the area of a
disc of radius 0.958 r to 0.969 r (0.9635 r on average) depending on the direction it is seen from, and is
a polygon, so rim pixels differ: mean centroid shift under 0.005 px, but up to 0.4-0.77 px for a small or
cut blob."""

SHORTCUT_RAYS = 65536
"""From this many (frame, ball, pixel) rays on, render skips the plane tests of rays that surely hit."""
BOX_RAYS = 65536
"""From this many (frame, ball, pixel) rays on, render tests each ball on the pixels of its bounding box only
(`_boxes`); below, on every pixel (fewer, larger operations cost less there). The images are the same."""
BOX_SLACK = 1e-5
"""The boxes' allowance for float rounding: they bound a sphere of radius sqrt(r^2 (1 + s) + s |c - eye|^2),
s = BOX_SLACK, widened by BOX_MARGIN_PX (float32 rounding in the ray test is below 1e-6 |c - eye|^2)."""
BOX_MARGIN_PX = 1.0
"""The boxes' margin around that sphere's outline, px."""
NEAR = 0.01
"""World's near clipping plane: depth along the optical axis, world units."""
FAR = 100.0
"""World's far clipping plane, world units."""

_CACHE: dict[tuple, dict[str, torch.Tensor]] = {}


def hull_planes() -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (80, 3) and offsets (80,) of pybullet's tessellated unit sphere: n . x <= h.

    The convex hull of 42 unit vectors, btShapeHull's low-resolution sample directions: the icosahedron with
    vertices at the poles and on two rings at z = +-1/sqrt(5) (the upper ring at azimuths 0, 72, ... degrees,
    the lower at 36, 108, ...), and the midpoints of its 30 edges pushed out to the sphere; each of the 20
    faces splits into 4 triangles. Multiply h by the radius for a ball (h is 0.934 to 0.944).
    """
    s = 1.0 / math.sqrt(5.0)
    ring = [
        (2 * s * math.cos(math.radians(36 * i)), 2 * s * math.sin(math.radians(36 * i)), s * (-1) ** i)
        for i in range(10)
    ]
    verts = [np.array(v) for v in [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0), *ring]]
    faces = []
    for k in range(5):
        u0, l0, u1, l1 = 2 + 2 * k, 3 + 2 * k, 2 + (2 * k + 2) % 10, 3 + (2 * k + 2) % 10
        faces += [(0, u0, u1), (1, l0, l1), (u0, l0, u1), (l0, l1, u1)]
    mid: dict[tuple[int, int], int] = {}

    def midpoint(i: int, j: int) -> int:
        if (i, j) not in mid:
            m = verts[i] + verts[j]
            verts.append(m / np.linalg.norm(m))
            mid[(i, j)] = mid[(j, i)] = len(verts) - 1
        return mid[(i, j)]

    tris = []
    for a, b, c in faces:
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        tris += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    v = np.array(verts)[np.array(tris)]  # (80, 3 corners, 3)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.einsum("fc,fc->f", n, v[:, 0])
    return n * np.sign(h)[:, None], np.abs(h)  # outward normals


def rays(cam: C.CameraConfig = C.DEFAULT, device: torch.device | str = "cpu", dtype=torch.float32) -> torch.Tensor:
    """Ray directions (H W, 3) through the pixel centres, camera body frame, forward component 1 (unitless).

    Row-major pixel order (row v, then column u), as the image is stored; cached per (cam, device, dtype).
    """
    return _geometry(cam, torch.device(device), dtype)["d"]


def _geometry(cam: C.CameraConfig, device: torch.device, dtype) -> dict[str, torch.Tensor]:
    """Per-camera constants: rays d (P, 3) with forward component 1, unit rays transposed (3, P), 1 / |d| (P,),
    the eye (3,) in world units, the hull's normals transposed (3, F) and offsets (F,)."""
    key = (cam, device, dtype)
    if key not in _CACHE:
        u = torch.arange(cam.width, dtype=torch.float64) + 0.5
        v = torch.arange(cam.height, dtype=torch.float64) + 0.5
        vv, uu = torch.meshgrid(v, u, indexing="ij")
        cu, cv = cam.c
        d = torch.stack([torch.ones_like(uu), -(uu - cu) / cam.f, -(vv - cv) / cam.f], dim=-1).reshape(-1, 3)
        n, h = hull_planes()
        norm = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]).sqrt()  # IEEE ops: alike in every build
        g = {"d": d, "unitT": (d / norm[:, None]).T.contiguous(), "inv": 1.0 / norm, "eye": torch.tensor(cam.position)}
        g |= {"n": torch.as_tensor(n.T.copy()), "h": torch.as_tensor(h)}
        _CACHE[key] = {k: t.to(device=device, dtype=dtype) for k, t in g.items()}
        _CACHE[key]["hmin"] = float(_CACHE[key]["h"].min())  # the inscribed radius / r, in dtype
    return _CACHE[key]


def _check(pos: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor, radius: torch.Tensor, color: torch.Tensor,
           values: bool = True):  # fmt: skip
    if pos.ndim != 3 or pos.shape[-1] != 3:
        raise ValueError(f"render: pos must have shape (B, K, 3) (world units), got {tuple(pos.shape)}")
    B, K = pos.shape[:2]
    expected = {"pitch": (pitch, (B,)), "yaw": (yaw, (B,)), "radius": (radius, (K,)), "color": (color, (K, 3))}
    for name, (t, shape) in expected.items():
        if tuple(t.shape) != shape:
            got = tuple(t.shape)
            raise ValueError(f"render: {name} must have shape {shape} for pos of shape {tuple(pos.shape)}, got {got}")
    if values and not _valid(pos, pitch, yaw, radius, color):
        _raise_invalid(pos, pitch, yaw, radius, color)


def _valid(pos, pitch, yaw, radius, color) -> bool:
    """Whether every position and angle is finite, every radius finite and positive and every colour channel in
    [0, 1] (NaN is not): numpy on the CPU (microseconds a frame), one device sync elsewhere."""
    ts = (pos, pitch, yaw, radius, color)
    if all(t.device.type == "cpu" for t in ts):
        try:
            p, a, b, r, c = (t.detach().numpy() for t in ts)
            return bool(np.isfinite(p).all() and np.isfinite(a).all() and np.isfinite(b).all()
                        and np.isfinite(r).all() and (r > 0).all() and ((c >= 0) & (c <= 1)).all())  # fmt: skip
        except TypeError:  # a dtype numpy lacks (bfloat16)
            pass
    ok = [torch.isfinite(pos).all(), torch.isfinite(pitch).all(), torch.isfinite(yaw).all(),
          (torch.isfinite(radius) & (radius > 0)).all(), ((color >= 0) & (color <= 1)).all()]  # fmt: skip
    return bool(torch.stack([t.to(pos.device) for t in ok]).all())


def _raise_invalid(pos, pitch, yaw, radius, color):
    """The ValueError naming the first invalid value: the ball (index k into the K balls) or the frame b."""
    bad = ~torch.isfinite(pos).all(-1)  # (B, K)
    if bad.any():
        b, k = (int(i) for i in bad.nonzero()[0])
        value = tuple(pos[b, k].tolist())
        raise ValueError(
            f"render: pos[{b}, {k}] of ball {k} = {value} is not finite (valid: 3 finite numbers, world units)"
        )
    for name, t in (("pitch", pitch), ("yaw", yaw)):
        bad = ~torch.isfinite(t)
        if bad.any():
            b = int(bad.nonzero()[0, 0])
            raise ValueError(f"render: {name}[{b}] = {t[b].item()} is not finite (valid: finite degrees)")
    bad = ~(torch.isfinite(radius) & (radius > 0))
    if bad.any():
        k = int(bad.nonzero()[0, 0])
        raise ValueError(
            f"render: radius of ball {k} = {radius[k].item()} is outside the valid range (0, inf) world units"
        )
    k = int((~((color >= 0) & (color <= 1)).all(-1)).nonzero()[0, 0])
    value = tuple(color[k].tolist())
    raise ValueError(f"render: color of ball {k} = {value} is outside the valid range: 3 numbers in [0, 1]")


@torch.no_grad()
def render(
    pos: torch.Tensor,
    pitch: torch.Tensor,
    yaw: torch.Tensor,
    radius: torch.Tensor,
    color: torch.Tensor,
    background: float,
    cam: C.CameraConfig = C.DEFAULT,
    out: torch.Tensor | None = None,
    *,
    hull: bool = True,
    dtype: torch.dtype = torch.float32,
    validate: bool = True,
    compiled: bool | None = None,
) -> torch.Tensor:
    """Camera images (B, 3, H, W) float32 in [0, 1] of K flat-coloured balls, on pos's device.

    pos: (B, K, 3) ball centres, world units. pitch, yaw: (B,) camera angles in degrees (aifpaper.camera's
    conventions; the camera sits at cam.position). radius: (K,) world units. color: (K, 3) RGB in [0, 1].
    background: gray level in [0, 1]. out: optional (B, 3, H, W) float32 tensor on pos's device, filled and
    returned. hull: draw pybullet's tessellated spheres (exact, the default) or true spheres of radius
    RADIUS_SCALE * radius. dtype: of the ray arithmetic; float32 (default) agrees with pybullet exactly as
    well as float64 and is faster. Inputs may be numpy arrays or tensors; all are moved to pos's device.
    Not differentiable (hard edges): runs under no_grad. A ValueError names the first bad input: a shape, a
    position or angle that is NaN or infinite, a radius that is not positive and finite, a colour outside [0, 1]
    (the ball by its index k). validate=False checks the shapes only: the trial loop's worlds (aifpaper.worlds),
    whose scenes were validated when built, render every refresh without a host sync. compiled: None (the
    default) draws with render.c where it applies (the CPU, hull, float32, K <= MAX_COMPILED, pinned numerics)
    and builds, else with torch; False always with torch; True with render.c or a RuntimeError saying why not.

    Where two balls' surfaces lie at exactly the same depth (two balls of one radius at one centre), the pixel
    takes the ball of the lower index. pybullet's rasteriser has no such rule there (z-fighting: for two balls
    at (4, 0, 1) it draws 7 of the 16 pixels in one colour and 9 in the other), so these pixels are the only
    ones where the two renderers may disagree.
    """
    pos, pitch, yaw, radius, color = (torch.as_tensor(t) for t in (pos, pitch, yaw, radius, color))
    _check(pos, pitch, yaw, radius, color, validate)
    if not 0.0 <= float(background) <= 1.0:
        raise ValueError(f"render: background = {background!r} is outside the valid range [0, 1]")
    B, K = pos.shape[:2]
    dev = pos.device
    shape = (B, 3, cam.height, cam.width)
    if out is not None and not (
        tuple(out.shape) == shape and out.dtype == torch.float32 and out.device == dev and out.is_contiguous()
    ):
        got = f"{out.dtype} {tuple(out.shape)} on {out.device}" + ("" if out.is_contiguous() else ", not contiguous")
        raise ValueError(f"render: out must be a contiguous float32 tensor of shape {shape} on {dev}, got {got}")
    if out is None:
        out = torch.empty(shape, device=dev)
    if K == 0:
        return out.fill_(float(background))
    g = _geometry(cam, dev, dtype)
    R = C.rotation(pitch.to(dev, dtype), yaw.to(dev, dtype))  # (B, 3, 3)
    rel = pos.to(dtype) - g["eye"]  # (B, K, 3): centres relative to the eye, world frame
    oc = rel @ R  # rows R^T (c - eye): the centres in the camera frames
    r = radius.to(dev, dtype) * (1.0 if hull else RADIUS_SCALE)
    if compiled is not False and _compiled(dev, hull, dtype, K, compiled):
        return _draw_compiled(rel, oc, r, R, g, color, float(background), out)
    b = oc @ g["unitT"]  # (B, K, P): distance along each unit ray to the point nearest the centre
    oo = (oc * oc).sum(-1)
    c = oo - r * r
    if b.numel() >= BOX_RAYS:
        boxed = _render_boxes(rel, oc, r, oo, c, b, R, g, cam, hull, color, float(background), out)
        if boxed is not None:
            return boxed
    bb = b * b
    meets = bb >= c[..., None]  # the ray's line meets the (circumscribed) sphere
    if hull:
        depth = _hull_depth(rel, oc, r, oo, R, g, bb, meets)
    else:
        t = (b - (bb - c[..., None]).clamp(min=0).sqrt()) * g["inv"]  # depth of the near intersection
        depth = torch.where(meets & (t > NEAR) & (t < FAR), t, math.inf)
    near, k = depth.min(dim=1)  # (B, P): the nearest ball of each pixel; a tie goes to the lower index
    k.masked_fill_(near == math.inf, K)
    lut = torch.cat([color.to(dev, torch.float32), torch.full((1, 3), float(background), device=dev)])  # (K+1, 3)
    out.view(B, 3, -1).copy_(lut.index_select(0, k.view(-1)).view(B, -1, 3).transpose(1, 2))
    return out


# -- render.c ---------------------------------------------------------------------------------------------------
SOURCE = Path(__file__).with_name("render.c")
"""The compiled hull renderer's source, shipped in the package."""
FLAGS = ("-O3", "-std=gnu11", "-fPIC", "-shared", "-ffp-contract=off")
"""Its gcc flags: no fused multiply-add (torch's products round each term) and no -ffast-math; no ISA flags,
since nothing in it is summed across vector lanes (every CPU computes the same bits)."""
MAX_COMPILED = 8
"""The most balls render.c draws."""


def _declare(lib: ctypes.CDLL) -> None:
    i32, i64, f32, ptr = ctypes.c_int, ctypes.c_int64, ctypes.c_float, ctypes.c_void_p
    lib.aif_render.argtypes = [i64, i32, i64, i32, i32, *[ptr] * 8, f32, f32, f32, ptr, ptr]
    lib.aif_render.restype = i32


LIBRARY = native.Library(SOURCE, FLAGS, "the hull renderer's library", numerics.warn_once, _declare)
"""render.c's library, built and checked on first use."""


def compiled_unavailable() -> str | None:
    """Why render.c cannot draw here (no compiler, a failed build), or None where it can. Never raises."""
    return LIBRARY.why()


def _compiled(dev: torch.device, hull: bool, dtype: torch.dtype, K: int, asked: bool | None) -> bool:
    """Whether render.c draws this call (`render`'s compiled: None or True); RuntimeError where True cannot."""
    pinned = asked or numerics.MODE == "pinned"  # native MKL may fuse the torch code's products: then they differ
    fits = dev.type == "cpu" and hull and dtype == torch.float32 and K <= MAX_COMPILED and pinned
    if fits and LIBRARY.get() is not None:
        return True
    if asked:
        why = LIBRARY.why() or f"it draws hull=True float32 images of up to {MAX_COMPILED} balls on the CPU"
        raise RuntimeError(f"render: compiled=True, but render.c cannot draw this call ({why})")
    return False


def _draw_compiled(rel, oc, r, R, g, color, background: float, out: torch.Tensor) -> torch.Tensor:
    """render's hull images by render.c from the centres rel (B, K, 3) and oc (B, K, 3) that render computed."""
    B, K = rel.shape[:2]
    P, F = g["d"].shape[0], g["h"].shape[0]
    lut = torch.cat([color.to(torch.float32), torch.full((1, 3), background)])
    parts = [t.contiguous() for t in (oc, rel, R, r, g["unitT"], g["d"], g["n"], g["h"])]
    shortcut = B * K * P >= SHORTCUT_RAYS  # _hull_depth's sure hits, where render takes them
    if LIBRARY.get().aif_render(B, K, P, F, int(shortcut), *[t.data_ptr() for t in parts], g["hmin"], NEAR, FAR,
                             lut.data_ptr(), out.data_ptr()):  # fmt: skip
        raise MemoryError("render: render.c could not allocate its scratch memory")
    return out


def _hull_depth(rel, oc, r, oo, R, g, bb, meets) -> torch.Tensor:
    """Depths (B, K, P) of the rays' entries into the hulls (inf: no hit, 1: a hit whose depth is not needed).

    Only rays whose line meets a ball's circumscribed sphere can hit its hull. In large batches a ray that
    is the only one of its pixel to meet a circumscribed sphere, and meets the inscribed sphere (radius
    h_min r) of a ball that lies wholly between the clipping planes, is a hit without further test; every
    other candidate ray is intersected with the 80 planes (slab test: the latest entry through a front
    plane against the earliest exit through a back plane).
    """
    n, h = g["n"], g["h"]
    if meets.numel() >= SHORTCUT_RAYS:
        safe = (oc[..., 0] - r > NEAR) & (oc[..., 0] + r < FAR)  # (B, K)
        inner = bb >= (oo - (h.min() * r) ** 2)[..., None]
        single = meets.view(torch.uint8).sum(1, keepdim=True, dtype=torch.uint8) == 1
        sure = inner & single & safe[..., None]
        depth = torch.full_like(bb, math.inf).masked_fill_(sure, 1.0)
        test = meets & ~sure
    else:
        depth, test = torch.full_like(bb, math.inf), meets
    B, K, P = bb.shape
    (q,) = test.view(-1).nonzero(as_tuple=True)  # the candidates in (b, k, pixel) order
    if q.numel() == 0:
        return depth
    bk, pi = q // P, q % P
    dw = torch.einsum("nij,nj->ni", R.index_select(0, bk // K), g["d"].index_select(0, pi))  # (N, 3): t is the depth
    nd = dw @ n  # (N, F)
    num = (r[:, None] * h + rel @ n).view(B * K, -1).index_select(0, bk)  # plane f: t (n . dw) <= r h + n . (c - eye)
    t = num / nd
    front = nd < 0
    enter = torch.where(front, t, -math.inf).amax(-1)
    free = front | (num >= 0)  # no upper bound; a plane parallel to the ray (nd == 0) passes or blocks it
    leave = torch.where(nd > 0, t, torch.where(free, math.inf, -math.inf)).amin(-1)
    hit = (enter <= leave) & (enter > NEAR) & (enter < FAR)
    depth.view(-1).index_copy_(0, q, torch.where(hit, enter, math.inf))
    return depth


def _boxes(oc: torch.Tensor, r: torch.Tensor, cam: C.CameraConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Each ball's pixel box: first column and row (B, K, 2) and width and height (B, K, 2) int64 (0: empty).

    The box holds every pixel whose ray's line meets the ball's circumscribed sphere, as render computes it
    in float32 (rounding included: BOX_SLACK, BOX_MARGIN_PX), so that no pixel outside it can take the ball.
    In the camera frame (x forward) a line through the eye along (1, y, z) comes within rho of the centre
    (x, y_c, z_c) only if its projection onto the x-y plane comes within rho of (x, y_c): y between the roots
    of y^2 (x^2 - rho^2) - 2 x y_c y + y_c^2 - rho^2, u = c_u - f y (and z, v alike). A sphere that reaches the
    plane x = 0 through the eye (x^2 <= rho^2, a ball beside or around the camera) gets the whole image.
    """
    o = oc.to(torch.float64)
    x = o[..., 0]
    rho2 = (r.to(torch.float64) ** 2 * (1.0 + BOX_SLACK))[None] + BOX_SLACK * (o * o).sum(-1)  # (B, K)
    den = x * x - rho2
    bounded = den > 1e-3 * rho2
    den = torch.where(bounded, den, 1.0)
    size = torch.tensor([cam.width, cam.height], dtype=torch.float64, device=oc.device)
    centre = torch.tensor(cam.c, dtype=torch.float64, device=oc.device)
    lat = o[..., 1:]  # (B, K, 2): y_c, z_c
    root = (rho2[..., None] * (x[..., None] ** 2 + lat * lat - rho2[..., None]).clamp(min=0)).sqrt()
    top, bottom = ((x[..., None] * lat + sign * root) / den[..., None] for sign in (1.0, -1.0))  # roots (y, z)
    lo = centre - cam.f * top - BOX_MARGIN_PX  # px: the lowest u, v a pixel centre inside may have
    hi = centre - cam.f * bottom + BOX_MARGIN_PX
    first = torch.where(bounded[..., None], (lo - 0.5).ceil(), 0.0).clamp(min=0.0).minimum(size)
    last = torch.where(bounded[..., None], (hi - 0.5).floor(), size - 1).clamp(min=-1.0).minimum(size - 1)
    return first.long(), (last - first + 1).clamp(min=0).long()


def _render_boxes(rel, oc, r, oo, c, b, R, g, cam: C.CameraConfig, hull: bool, color: torch.Tensor,
                  background: float, out: torch.Tensor) -> torch.Tensor | None:  # fmt: skip
    """render's images from each ball's box of pixels (_boxes), or None where the boxes would cover more than
    a quarter of the (frame, ball, pixel) rays (render then tests every pixel).

    The rays render tests on every pixel, on the box pixels only, each computed as render computes it (the
    same operations on the same values: the elements of b, the same plane tests in the same order), so the
    images are the same bit for bit. Every box is laid out on one grid (the largest box's size), row by row,
    boxes in (b, k) order: render's nonzero over (B, K, P) lists its rays in that order too. A pixel takes its
    nearest hit, the lower index on a tie (as depth.min over the balls)."""
    B, K, P = b.shape
    dev = b.device
    first, size = _boxes(oc, r, cam)
    su, sv = (int(x) for x in size.view(-1, 2).amax(0))
    if su * sv * 4 > P:
        return None
    u = first[..., :1, None] + torch.arange(su, device=dev)  # (B, K, 1, su)
    v = first[..., 1:, None] + torch.arange(sv, device=dev)[:, None]  # (B, K, sv, 1)
    valid = (u < first[..., :1, None] + size[..., :1, None]) & (v < first[..., 1:, None] + size[..., 1:, None])
    pix = torch.where(valid, v * cam.width + u, 0).view(-1)  # (N,) = (B K S,): ascending where valid
    valid = valid.view(B * K, -1)
    S = valid.shape[1]
    ball = torch.arange(B * K, device=dev).repeat_interleave(S)  # (N,) each candidate's b K + k
    bb = b.view(-1).index_select(0, ball * P + pix).view(B * K, S)  # render's b, element by element
    bc, bb = bb, bb * bb
    meets = (bb >= c.view(-1, 1)) & valid  # the ray's line meets the (circumscribed) sphere
    q = ball // K * P + pix  # (N,) the candidate's pixel in the batch
    if hull:
        n, h = g["n"], g["h"]
        if B * K * P >= SHORTCUT_RAYS:  # _hull_depth's sure hits, as it finds them
            safe = (oc[..., 0] - r > NEAR) & (oc[..., 0] + r < FAR)
            inner = bb >= (oo - (h.min() * r) ** 2).view(-1, 1)
            count = torch.zeros(B * P, dtype=torch.uint8, device=dev).index_add_(0, q, meets.view(-1).to(torch.uint8))
            sure = inner & (count.index_select(0, q).view(B * K, S) == 1) & safe.view(-1, 1)
            depth = torch.full_like(bb, math.inf).masked_fill_(sure, 1.0)
            test = meets & ~sure
        else:
            depth, test = torch.full_like(bb, math.inf), meets
        (sel,) = test.view(-1).nonzero(as_tuple=True)  # in (b, k, pixel) order, as _hull_depth's
        if sel.numel():
            bk, pi = ball.index_select(0, sel), pix.index_select(0, sel)
            dw = torch.einsum("nij,nj->ni", R.index_select(0, bk // K), g["d"].index_select(0, pi))  # as _hull_depth
            nd = dw @ n
            num = (r[:, None] * h + rel @ n).view(B * K, -1).index_select(0, bk)
            t = num / nd
            front = nd < 0
            enter = torch.where(front, t, -math.inf).amax(-1)
            free = front | (num >= 0)
            leave = torch.where(nd > 0, t, torch.where(free, math.inf, -math.inf)).amin(-1)
            hit = (enter <= leave) & (enter > NEAR) & (enter < FAR)
            depth.view(-1).index_copy_(0, sel, torch.where(hit, enter, math.inf))
    else:
        t = (bc - (bb - c.view(-1, 1)).clamp(min=0).sqrt()) * g["inv"].index_select(0, pix).view(B * K, S)
        depth = torch.where(meets & (t > NEAR) & (t < FAR), t, math.inf)
    depth = depth.view(-1)
    near = torch.full((B * P,), math.inf, dtype=depth.dtype, device=dev).scatter_reduce_(0, q, depth, "amin")
    ks = ball % K
    (win,) = ((depth < math.inf) & (depth == near.index_select(0, q))).nonzero(as_tuple=True)
    qw, kw = q.index_select(0, win), ks.index_select(0, win)
    lowest = torch.full((B * P,), K, dtype=torch.long, device=dev).scatter_reduce_(0, qw, kw, "amin")
    (one,) = (kw == lowest.index_select(0, qw)).nonzero(as_tuple=True)  # one candidate per pixel hit
    qw, kw = qw.index_select(0, one), kw.index_select(0, one)
    at = (qw + qw // P * (2 * P))[:, None] + P * torch.arange(3, device=dev)  # (n, 3) into out (B, 3, P)
    rgb = color.to(dev, torch.float32).index_select(0, kw)
    out.view(-1).fill_(background).index_copy_(0, at.view(-1), rgb.view(-1))
    return out


def render_world(world) -> np.ndarray:
    """The torch image (3, H, W) float32 in [0, 1] of a World's current state (its balls, true orientation)."""
    radius, color = _scene_tensors(world.scene)
    pitch, yaw = world.orientation()
    angles = torch.tensor([[pitch], [yaw]], dtype=torch.float64)
    img = render(
        torch.from_numpy(world.pos)[None], angles[0], angles[1], radius, color, world.scene.background, world.cam
    )
    return img[0].numpy()


@functools.lru_cache(maxsize=64)
def _scene_tensors(scene) -> tuple[torch.Tensor, torch.Tensor]:
    """A scene's radii (K,) and colours (K, 3) as tensors."""
    radius = torch.tensor([b.radius for b in scene.balls], dtype=torch.float64)
    return radius, torch.tensor([b.color for b in scene.balls], dtype=torch.float32)
