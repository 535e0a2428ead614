"""The torch renderer (aifpaper.render) against World's pybullet frames, and its own contract.

The reference is always pybullet's TinyRenderer, World._render(pitch, yaw): World.render() may itself draw
with the torch renderer (SceneConfig.renderer).
"""

import numpy as np
import pytest
import torch
from _world import World

from aifpaper import camera as C
from aifpaper import colors
from aifpaper import render as R
from aifpaper.world import Ball, SceneConfig

N_SCENES = 1000
BG = 0.8
RGB = np.array([rgb for _, rgb in colors.OBJECTS], dtype=np.float32)


def _world(K: int, radius: float = 0.5, cam: C.CameraConfig = C.DEFAULT) -> World:
    balls = tuple(Ball(colors.NAMES[k], (4.0, 0.0, 1.0 + k), radius=radius) for k in range(K))
    return World(SceneConfig(balls, background=BG), cam=cam)


def _pybullet(w: World, pos: np.ndarray, pitch: float, yaw: float) -> np.ndarray:
    w.set_positions(pos)
    w.set_orientation(pitch, yaw)
    return w._render(*w.orientation())


def _torch(pos, pitch, yaw, radius=0.5, cam=C.DEFAULT, **kw) -> np.ndarray:
    """(B, 3, H, W) numpy images of B scenes with K balls each, coloured as objects 0..K-1."""
    pos = torch.as_tensor(np.asarray(pos, dtype=np.float64))
    K = pos.shape[1]
    rad = torch.full((K,), radius, dtype=torch.float64)
    img = R.render(pos, torch.as_tensor(pitch), torch.as_tensor(yaw), rad, torch.as_tensor(RGB[:K]), BG, cam, **kw)
    return img.numpy()


def _scenes(n: int, seed: int, radius: float = 0.5) -> list[tuple[np.ndarray, float, float]]:
    """n random scenes (positions (K, 3), pitch, yaw): K = 1-4 balls, often in view, sometimes overlapping."""
    rng = np.random.default_rng(seed)
    walls = SceneConfig.static(red=(4.0, 0.0, 1.0))
    (wy0, wy1), (wz0, wz1) = walls.walls_y, walls.walls_z
    out = []
    for _ in range(n):
        K = int(rng.integers(1, 5))
        x = rng.uniform(2.5, 6.0, K)
        y = rng.uniform(wy0 + radius, wy1 - radius, K)
        z = rng.uniform(max(wz0 + radius, -2.0), min(wz1 - radius, 4.0), K)
        out.append((np.stack([x, y, z], axis=-1), float(rng.uniform(-30, 30)), float(rng.uniform(-30, 30))))
    return out


def _both(scenes, radius: float = 0.5, **kw) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """pybullet and torch images of the scenes: one World per K, one torch batch per K."""
    pb_imgs, th_imgs = [None] * len(scenes), [None] * len(scenes)
    for K in range(1, 5):
        idx = [i for i, (p, _, _) in enumerate(scenes) if len(p) == K]
        if not idx:
            continue
        with _world(K, radius) as w:
            for i in idx:
                pb_imgs[i] = _pybullet(w, *scenes[i])
        pos = np.stack([scenes[i][0] for i in idx])
        th = _torch(pos, np.array([scenes[i][1] for i in idx]), np.array([scenes[i][2] for i in idx]), radius, **kw)
        for j, i in enumerate(idx):
            th_imgs[i] = th[j]
    return pb_imgs, th_imgs


def _agreement(scenes, pb_imgs, th_imgs, min_px: int = 4) -> tuple[float, np.ndarray]:
    """(fraction of identical pixels, (n, 2) centroid differences (u, v) in px of the balls with at least
    min_px pixels in both images)."""
    same = total = 0
    errs = []
    for (pos, _, _), a, b in zip(scenes, pb_imgs, th_imgs):
        eq = np.all(a == b, axis=0)
        same, total = same + int(eq.sum()), total + eq.size
        for k in range(len(pos)):
            ma, mb = (np.all(img == RGB[k][:, None, None], axis=0) for img in (a, b))
            if ma.sum() >= min_px and mb.sum() >= min_px:
                (va, ua), (vb, ub) = np.nonzero(ma), np.nonzero(mb)
                errs.append((ub.mean() - ua.mean(), vb.mean() - va.mean()))
    return same / total, np.array(errs).reshape(-1, 2)


@pytest.fixture(scope="module")
def thousand():
    scenes = _scenes(N_SCENES, seed=2024)
    return scenes, *_both(scenes)


def test_thousand_scenes_match_pybullet(thousand):
    scenes, pb_imgs, th_imgs = thousand
    frac, errs = _agreement(scenes, pb_imgs, th_imgs)
    seen = sum(
        int(np.any(np.all(a == RGB[k][:, None, None], 0)))
        for (p, _, _), a in zip(scenes, pb_imgs)
        for k in range(len(p))
    )
    assert seen > 0.6 * sum(len(p) for p, _, _ in scenes)  # the balls are mostly in view
    assert len(errs) > 1500
    assert frac >= 0.9999, f"{100 * frac:.4f} % of pixels identical"  # measured: all 1,024,000 (seed 0: 2 differ)
    assert np.abs(errs).max() <= 0.1, f"worst centroid error {np.abs(errs).max():.3f} px"


def test_sphere_model_within_99_5_percent(thousand):
    scenes, pb_imgs, _ = thousand
    _, th_imgs = _both(scenes, hull=False)  # pybullet frames rendered again: cheap
    frac, errs = _agreement(scenes, pb_imgs, th_imgs)
    assert frac >= 0.995, f"{100 * frac:.3f} % of pixels identical"  # measured 99.94 %
    assert np.abs(errs.mean(axis=0)).max() < 0.02  # unbiased: the samples are at the pixel centres
    assert np.abs(errs).max() < 1.0


@pytest.mark.parametrize("radius", [0.3, 0.8])
def test_other_radii_match_pybullet(radius):
    scenes = _scenes(200, seed=7, radius=radius)
    frac, errs = _agreement(scenes, *_both(scenes, radius))
    assert frac >= 0.9999 and len(errs) > 200


def test_batched_equals_one_by_one(thousand):
    scenes, _, th_imgs = thousand  # batched per K, large enough for the inscribed-sphere shortcut
    for i in range(0, 200, 7):
        pos, pitch, yaw = scenes[i]
        one = _torch(pos[None], np.array([pitch]), np.array([yaw]))[0]
        assert np.array_equal(one, th_imgs[i])
        assert np.array_equal(one, _torch(pos[None], np.array([pitch]), np.array([yaw]), dtype=torch.float64)[0])


def test_non_square_camera_matches_pybullet():
    cam = C.CameraConfig(width=48, height=24, fov_rad=1.2)
    scenes = [s for s in _scenes(60, seed=3) if len(s[0]) == 2]
    with _world(2, cam=cam) as w:
        pb_imgs = [_pybullet(w, *s) for s in scenes]
    th = _torch(
        np.stack([s[0] for s in scenes]), np.array([s[1] for s in scenes]), np.array([s[2] for s in scenes]), cam=cam
    )
    frac, errs = _agreement(scenes, pb_imgs, list(th))
    assert th.shape == (len(scenes), 3, 24, 48) and frac >= 0.9999 and len(errs) > 10


def test_sample_point_is_the_pixel_centre():
    """The torch rays pass through (i + 0.5, j + 0.5): a ball centred on a pixel centre lights it."""
    cam = C.DEFAULT
    u, v = 20.5, 9.5
    direction = C.rotation(5.0, -10.0) @ np.array([1.0, -(u - cam.c[0]) / cam.f, -(v - cam.c[1]) / cam.f])
    pos = np.asarray(cam.position) + 4.0 * direction
    img = _torch(pos[None, None], np.array([5.0]), np.array([-10.0]))[0]
    mask = np.all(img == RGB[0][:, None, None], axis=0)
    vs, us = np.nonzero(mask)
    assert mask[9, 20] and abs(us.mean() + 0.5 - u) < 0.25 and abs(vs.mean() + 0.5 - v) < 0.25
    assert np.allclose(C.project(pos, 5.0, -10.0, cam), (u, v))


def test_near_ball_occludes_far_ball_whatever_the_order():
    near, far = (3.0, 0.0, 1.0), (5.0, 0.2, 1.1)
    for order in ((near, far), (far, near)):
        img = _torch(np.array([order]), np.zeros(1), np.zeros(1))[0]
        near_k = order.index(near)
        assert np.array_equal(img[:, 16, 16], RGB[near_k])
        assert not np.any(np.all(img == RGB[1 - near_k][:, None, None], axis=0))  # hidden behind the near one
    partly = np.array([[(3.0, 0.0, 1.0), (5.0, 1.2, 1.0)]])
    img = _torch(partly, np.zeros(1), np.zeros(1))[0]
    with _world(2) as w:
        ref = _pybullet(w, partly[0], 0.0, 0.0)
    assert np.any(np.all(img == RGB[1][:, None, None], axis=0)) and np.array_equal(img, ref)


def _is(img: np.ndarray, k: int) -> np.ndarray:
    return np.all(img == RGB[k][:, None, None], axis=0)


@pytest.mark.parametrize("at", [(4.0, 0.0, 1.0), (4.0, 0.3, 1.1), (3.0, -0.4, 0.6)])
def test_coincident_balls_draw_the_lower_index(at):
    """Two balls with one centre and radius tie at every depth: the rule is that the lower index is drawn, so
    the image is that ball's alone, in either order. (pybullet z-fights there: its image mixes the two.)"""
    pos = np.array([[at, at]])
    img = _torch(pos, np.zeros(1), np.zeros(1))[0]
    alone = _torch(pos[:, :1], np.zeros(1), np.zeros(1))[0]
    assert _is(alone, 0).sum() > 0 and np.array_equal(img, alone)
    swapped = R.render(torch.as_tensor(pos), torch.zeros(1), torch.zeros(1), torch.full((2,), 0.5, dtype=torch.float64),
                       torch.as_tensor(RGB[[1, 0]]), BG).numpy()[0]  # fmt: skip
    assert np.array_equal(_is(swapped, 1), _is(alone, 0)) and not _is(swapped, 0).any()
    with _world(2) as w:  # pybullet's tie is undefined: whichever colour it draws, only a ball's pixels get one
        ref = _pybullet(w, pos[0], 0.0, 0.0)
    assert np.array_equal(_is(ref, 0) | _is(ref, 1), _is(alone, 0))


def test_ball_behind_the_camera_is_not_drawn():
    pos = np.array([[(-4.0, 0.0, 1.0)]])
    assert np.all(_torch(pos, np.zeros(1), np.zeros(1)) == np.float32(BG))
    turned = _torch(pos, np.zeros(1), np.array([180.0]))[0]  # facing it: drawn in the centre
    assert np.array_equal(turned[:, 16, 16], RGB[0])


def test_background_only_when_nothing_in_view():
    pos = np.array([[(4.0, 0.0, 1.0), (4.0, 1.0, 2.0)]] * 2)
    img = _torch(pos, np.array([0.0, 80.0]), np.array([90.0, 0.0]))  # looking left, looking down
    assert np.all(img == np.float32(BG))
    empty = R.render(torch.zeros(3, 0, 3), torch.zeros(3), torch.zeros(3), torch.zeros(0), torch.zeros(0, 3), 0.25)
    assert empty.shape == (3, 3, 32, 32) and torch.all(empty == 0.25)


def test_output_shape_dtype_device_and_out():
    pos = torch.tensor([[(4.0, 0.5, 1.0), (5.0, -1.0, 1.5)]] * 5, dtype=torch.float64)
    args = (pos, torch.zeros(5), torch.linspace(-10, 10, 5), torch.tensor([0.5, 0.4]), torch.tensor(RGB[:2]), BG)
    img = R.render(*args)
    assert img.shape == (5, 3, 32, 32) and img.dtype == torch.float32 and img.device == pos.device
    assert float(img.min()) >= 0.0 and float(img.max()) <= 1.0
    assert torch.equal(R.render(*(a.numpy() if isinstance(a, torch.Tensor) else a for a in args)), img)  # numpy in
    out = torch.full((5, 3, 32, 32), -1.0)
    assert R.render(*args, out=out) is out and torch.equal(out, img)
    with pytest.raises(ValueError, match=r"out must be a contiguous float32 tensor of shape \(5, 3, 32, 32\)"):
        R.render(*args, out=torch.empty(5, 3, 32, 31))
    with pytest.raises(ValueError, match="out must be a contiguous float32"):
        R.render(*args, out=torch.empty(5, 3, 32, 32, dtype=torch.float64))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    scenes = [s for s in _scenes(100, seed=5) if len(s[0]) == 3]
    pos = torch.tensor(np.stack([s[0] for s in scenes]))
    args = (torch.tensor([s[1] for s in scenes]), torch.tensor([s[2] for s in scenes]), torch.full((3,), 0.5))
    cpu = R.render(pos, *args, torch.tensor(RGB[:3]), BG)
    gpu = R.render(pos.cuda(), *args, torch.tensor(RGB[:3]), BG)
    assert gpu.device.type == "cuda" and (gpu.cpu() != cpu).any(dim=1).float().mean() < 1e-4


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"pos": torch.zeros(2, 3)}, r"pos must have shape \(B, K, 3\)"),
        ({"pos": torch.zeros(4, 2, 2)}, r"pos must have shape \(B, K, 3\)"),
        ({"pitch": torch.zeros(4, 1)}, r"pitch must have shape \(4,\)"),
        ({"yaw": torch.zeros(3)}, r"yaw must have shape \(4,\)"),
        ({"radius": torch.ones(3)}, r"radius must have shape \(2,\)"),
        ({"color": torch.ones(2, 4)}, r"color must have shape \(2, 3\)"),
        ({"background": 1.5}, r"background = 1.5 is outside"),
    ],
)
def test_bad_inputs_raise(change, message):
    kw = {"pos": torch.zeros(4, 2, 3), "pitch": torch.zeros(4), "yaw": torch.zeros(4)}
    kw |= {"radius": torch.ones(2), "color": torch.ones(2, 3), "background": BG} | change
    with pytest.raises(ValueError, match=message):
        R.render(**kw)


def test_render_world_matches_the_world():
    with World(SceneConfig.triangle()) as w:
        for _ in range(30):
            w.command(12.0, -20.0)
            w.step()
        img = R.render_world(w)
        assert img.shape == (3, 32, 32) and img.dtype == np.float32
        assert np.array_equal(img, w._render(*w.orientation()))


def test_hull_planes_enclose_the_42_directions():
    n, h = R.hull_planes()
    assert n.shape == (80, 3) and np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert 0.934 < h.min() < h.max() < 0.944
    assert len({tuple(np.round(x, 9)) for x in n}) == 80  # 80 distinct faces
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(2000, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    inside = np.all(pts @ n.T <= h + 1e-12, axis=1)
    assert not inside.all() and np.all((0.934 * pts) @ n.T <= h)  # inside the sphere, outside the inner one
