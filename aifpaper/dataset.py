"""Training frames for the VAE (thesis §4.1.2).

Every ball is placed at a random pixel position that covers the view plus margins (projections spanning the
clip range [-10, 42] px), under random camera orientations, then back-projected onto the plane x = depth and
kept inside the walls by its own radius. Each ball is out of view in some frames, and each ball k >= 1 is
sometimes drawn onto an earlier one, so that every ball takes part in overlaps (K = 2: ball 1 onto ball 0,
as before). A collection is
cached in one compressed file under build/datasets/, keyed by a hash of its config and of the package's
source files (aifpaper.plumbing.cache.source_hash); the file holds the config and a SHA-256 of every array, checked
on every load, and a damaged or mismatched cache file is removed and rendered again with a warning.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import tempfile
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import camera as C
from .plumbing import atomic, paths
from .plumbing import cache as caches
from .plumbing.checks import integer, number, reals
from .plumbing.progress import bar
from .world import Ball, SceneConfig
from .worlds import Worlds

CHUNK = 256
"""Frames placed into one Worlds batch and rendered together (pybullet draws them one by one: the chunk only
saves the per-frame tensor work)."""


@dataclass(frozen=True)
class DatasetConfig:
    """What to collect. Ranges are inclusive-exclusive uniform draws."""

    n_frames: int = 47_000
    """Number of frames (thesis: about 47,000)."""
    seed: int = 0
    """Seed of every random draw."""
    balls: tuple[str, ...] = ("red", "blue")
    """Ball names in object-index order (their colours follow the names, aifpaper.colors)."""
    radii: tuple[float, ...] | None = None
    """Ball radii in object-index order, world units; None: 0.5 each (thesis). The walls keep every ball
    this far inside."""
    depth_x: float = 4.0
    """World x of the balls' plane, world units (thesis: 4)."""
    p_in_view: float = 0.8
    """Probability that a ball's centre is drawn inside the image; otherwise in the margin band."""
    p_overlap: float = 0.05
    """Probability that ball k >= 1 is drawn within `overlap_px` of an earlier ball (occlusions): of ball 0 for
    k = 1, of one of balls 0 ... k-1 drawn uniformly for k >= 2."""
    overlap_px: float = 5.0
    """Radius of the overlap draw, pixels."""
    pitch_range_deg: tuple[float, float] = (-20.0, 20.0)
    """Camera pitch range, degrees."""
    yaw_range_deg: tuple[float, float] = (-40.0, 40.0)
    """Camera yaw range, degrees."""

    def __post_init__(self):
        integer("DatasetConfig", "n_frames", self.n_frames, 1)
        if len(self.balls) < 1 or len(set(self.balls)) != len(self.balls):
            raise ValueError(f"DatasetConfig.balls = {self.balls!r} must be one or more distinct names")
        if self.radii is not None:
            object.__setattr__(self, "radii", reals("DatasetConfig", "radii", self.radii, len(self.balls), lo=0.0))
            if min(self.radii) <= 0:
                raise ValueError(f"DatasetConfig.radii = {self.radii!r}: every radius must be > 0 world units")
        for name in ("p_in_view", "p_overlap"):
            number("DatasetConfig", name, getattr(self, name), 0.0, 1.0)
        number("DatasetConfig", "depth_x", self.depth_x, 0.6, lo_open=True, unit=" world units")
        number("DatasetConfig", "overlap_px", self.overlap_px, 0.0, lo_open=True, unit=" px")
        for name in ("pitch_range_deg", "yaw_range_deg"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and -60 <= lo < hi <= 60):
                raise ValueError(f"DatasetConfig.{name} = {(lo, hi)!r}: need -60 <= lo < hi <= 60 degrees")

    def key(self) -> str:
        """Cache key: hash of the config and of the package's source files."""
        blob = json.dumps({"config": asdict(self), "source": caches.source_hash()}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass
class FrameSet:
    """A collection of frames and their labels (N frames, K balls)."""

    images: np.ndarray
    """uint8 (N, 3, H, W), RGB."""
    proj: np.ndarray
    """float32 (N, K, 2) true pixel coordinates (u, v), clipped to [-10, 42]."""
    orient: np.ndarray
    """float32 (N, 2) camera (pitch, yaw), degrees."""
    visible: np.ndarray
    """bool (N, K) ball centre in front of the camera and inside the image."""
    positions: np.ndarray
    """float32 (N, K, 3) world positions of the balls."""

    def __len__(self) -> int:
        return len(self.images)

    def subset(self, idx) -> FrameSet:
        return FrameSet(self.images[idx], self.proj[idx], self.orient[idx], self.visible[idx], self.positions[idx])


def _backproject(u: float, v: float, pitch: float, yaw: float, x: float, cam: C.CameraConfig):
    """World point on the plane X_world = x seen at pixel (u, v); None if the ray misses it."""
    cu, cv = cam.c
    ray_body = np.array([1.0, -(u - cu) / cam.f, -(v - cv) / cam.f])
    ray = C.rotation(pitch, yaw) @ ray_body
    if ray[0] <= 1e-6:
        return None
    s = (x - cam.position[0]) / ray[0]
    return np.asarray(cam.position) + s * ray


def _draw_pixel(rng: np.random.Generator, cfg: DatasetConfig, cam: C.CameraConfig):
    lo, hi = cam.clip_px
    if rng.random() < cfg.p_in_view:
        return rng.uniform(0, cam.width), rng.uniform(0, cam.height)
    while True:  # the margin band: inside the clip range, outside the image
        u, v = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if not C.inside(np.array([u, v]), cam):
            return u, v


def frame_bytes(n_frames: int, n_balls: int, cam: C.CameraConfig = C.DEFAULT) -> int:
    """Uncompressed size of a collection, bytes: images (3 x H x W uint8 per frame) and labels (proj, orient,
    visible, positions); an upper bound of its cache file."""
    per = 3 * cam.height * cam.width + n_balls * (2 * 4 + 1 + 3 * 4) + 2 * 4
    return int(n_frames) * per


def check_writable(folder: Path, need_bytes: int) -> None:
    """Fail before any work, with a one-line ValueError naming `folder`, if it cannot be created or written
    or has less than `need_bytes` free."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise ValueError(
            f"dataset cache folder {folder} is not writable ({type(err).__name__}: {err}); set AIFPAPER_BUILD to "
            "a writable folder or collect with cache=False"
        ) from err
    free = shutil.disk_usage(folder).free
    if free < need_bytes:
        raise ValueError(
            f"dataset cache folder {folder} has {free / 1e6:.1f} MB free, the collection needs about "
            f"{need_bytes / 1e6:.1f} MB; free some space or set AIFPAPER_BUILD to another folder"
        )


def collect(
    cfg: DatasetConfig = DatasetConfig(),
    cam: C.CameraConfig = C.DEFAULT,
    cache: bool = True,
    progress: bool = True,
) -> FrameSet:
    """Render (or load from build/datasets/) the frames of `cfg`. Deterministic by cfg.seed.

    With cache: a cache file that fails its checks (unreadable, an array's SHA-256, another config or key)
    is removed with a warning and rendered again; before rendering, the folder must be writable and hold
    frame_bytes(...) free bytes (ValueError naming the folder otherwise). An interrupted or failing run
    leaves no file behind.
    """
    folder = paths.build("datasets")
    path = folder / f"frames-{cfg.key()}.npz"
    if cache and path.exists():
        try:
            return _read_frames(path, cfg, key=cfg.key())
        except _BadCache as err:
            warnings.warn(f"dataset cache {path} is {err}; removed it, rendering again", stacklevel=2)
            path.unlink(missing_ok=True)
    if cache:
        check_writable(folder, frame_bytes(cfg.n_frames, len(cfg.balls), cam))
    out = _render(cfg, cam, progress)
    if cache:
        save_frames(out, path, cfg)  # atomic: its temporary file is removed on any failure or interrupt
    return out


def _render(cfg: DatasetConfig, cam: C.CameraConfig, progress: bool) -> FrameSet:
    rng = np.random.default_rng(cfg.seed)
    K = len(cfg.balls)
    radii = cfg.radii or (0.5,) * K
    balls = tuple(Ball(n, (cfg.depth_x, 0.0, 1.0), radius=r) for n, r in zip(cfg.balls, radii))
    scene = SceneConfig(balls, renderer="pybullet")  # the training frames are pybullet's, whatever the default
    (wy0, wy1), (wz0, wz1) = scene.walls_y, scene.walls_z
    N, H, W = cfg.n_frames, cam.height, cam.width
    out = FrameSet(
        np.empty((N, 3, H, W), np.uint8),
        np.empty((N, K, 2), np.float32),
        np.empty((N, 2), np.float32),
        np.empty((N, K), bool),
        np.empty((N, K, 3), np.float32),
    )
    B = min(N, CHUNK)
    with Worlds([scene] * B, cam) as worlds:
        pos, orient = np.empty((B, K, 3)), np.empty((B, 2))
        for n in bar(range(N), progress, desc="collect frames"):
            pitch, yaw = rng.uniform(*cfg.pitch_range_deg), rng.uniform(*cfg.yaw_range_deg)
            b = n % B
            for k, r_k in enumerate(radii):
                while True:
                    if k >= 1 and rng.random() < cfg.p_overlap:
                        j = 0 if k == 1 else int(rng.integers(k))  # K = 2 draws exactly what it always drew
                        u0, v0 = C.project(pos[b, j], pitch, yaw, cam)
                        r, a = cfg.overlap_px * math.sqrt(rng.random()), rng.uniform(0, 2 * math.pi)
                        u, v = u0 + r * math.cos(a), v0 + r * math.sin(a)
                    else:
                        u, v = _draw_pixel(rng, cfg, cam)
                    p = _backproject(u, v, pitch, yaw, cfg.depth_x, cam)
                    if p is not None and wy0 + r_k <= p[1] <= wy1 - r_k and wz0 + r_k <= p[2] <= wz1 - r_k:
                        pos[b, k] = p
                        break
            orient[b] = (pitch, yaw)
            if b == B - 1 or n == N - 1:  # a chunk drawn: render it (rows past the last frame repeat it)
                m = n - b
                pos[b + 1 :], orient[b + 1 :] = pos[b], orient[b]
                worlds.place(pos, orient)
                out.images[m : n + 1] = np.round(worlds.render()[: b + 1].numpy() * 255).astype(np.uint8)
                out.proj[m : n + 1] = worlds.projections()[: b + 1].numpy()
                out.orient[m : n + 1] = orient[: b + 1]
                out.visible[m : n + 1] = worlds.visible()[: b + 1].numpy()
                out.positions[m : n + 1] = pos[: b + 1]
    return out


def _array_sha256(a: np.ndarray) -> str:
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def save_frames(frames: FrameSet, path: Path, cfg: DatasetConfig | None = None):
    """Write a FrameSet atomically (temporary file, then rename) as a compressed .npz whose "meta" holds the
    config, its cache key and the SHA-256 of every array."""
    arrays = {k: getattr(frames, k) for k in FrameSet.__dataclass_fields__}
    meta = json.dumps(
        {
            "config": asdict(cfg) if cfg else None,
            "key": cfg.key() if cfg else None,
            "sha256": {k: _array_sha256(a) for k, a in arrays.items()},
        }
    )
    atomic.write(path, lambda tmp: np.savez_compressed(tmp, meta=np.array(meta), **arrays))


class _BadCache(Exception):
    """A dataset cache file that must not be trusted (the message says why)."""


def _read_frames(path: Path, cfg: DatasetConfig | None, key: str | None = None) -> FrameSet:
    try:
        with np.load(path, allow_pickle=False) as z:
            frames = FrameSet(**{k: z[k] for k in FrameSet.__dataclass_fields__})
            meta = json.loads(str(z["meta"]))
    except Exception as err:  # zipfile/KeyError/ValueError: all mean the same thing to the user
        raise _BadCache(f"unreadable ({type(err).__name__}: {err})") from err
    sums = meta.get("sha256") if isinstance(meta, dict) else None
    if not isinstance(sums, dict):
        raise _BadCache("without checksums (written by an earlier version)")
    for k in FrameSet.__dataclass_fields__:
        if sums.get(k) != _array_sha256(getattr(frames, k)):
            raise _BadCache(f"corrupt or edited (the SHA-256 of {k!r} does not match)")
    if cfg is not None and meta.get("config") != json.loads(json.dumps(asdict(cfg))):
        raise _BadCache("written for another config")
    if key is not None and meta.get("key") != key:
        raise _BadCache("written by another version of the package (another cache key)")
    return frames


def load_frames(path: Path, cfg: DatasetConfig | None = None) -> FrameSet:
    """Load a FrameSet written by save_frames, checking every array's SHA-256 and, given `cfg`, that it was
    written for that config; a file that fails is a ValueError naming the file and the fix."""
    try:
        return _read_frames(Path(path), cfg)
    except _BadCache as err:
        raise ValueError(
            f"dataset cache {path} is {err}; delete it and rerun `aifpaper collect` (or the notebook) to regenerate it"
        ) from err


def summary(frames: FrameSet, overlap_px: float = 4.8) -> dict:
    """Fractions of frames with each ball out of view, with any / all out of view, and with balls overlapping.

    Overlap: two visible balls whose centres are closer than `overlap_px` (about two apparent radii, 2.4 px).
    "overlapping" counts frames with any overlapping pair, "overlapping_per_ball" the frames in which ball k
    overlaps another.
    """
    out = ~frames.visible
    K = frames.visible.shape[1]
    per = np.zeros((len(frames), K), dtype=bool)
    for i in range(K):
        for j in range(i + 1, K):
            d = np.linalg.norm(frames.proj[:, i] - frames.proj[:, j], axis=1)
            both = frames.visible[:, i] & frames.visible[:, j] & (d < overlap_px)
            per[:, i] |= both
            per[:, j] |= both
    return {
        "frames": len(frames),
        "out_of_view": out.mean(0).round(4).tolist(),
        "any_out_of_view": float(out.any(1).mean()),
        "all_out_of_view": float(out.all(1).mean()),
        "overlapping": float(per.any(1).mean()),
        "overlapping_per_ball": per.mean(0).round(4).tolist(),
    }
