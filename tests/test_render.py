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


# -- the bounding boxes: the per-ball box path against the all-pixel path and an independent slow reference --


def _odd_scenes(n_sets: int, seed: int, frames: int) -> list[tuple]:
    """Sets of `frames` scenes (pos (n, K, 3), pitch, yaw, radius (K,), colour (K, 3), hull, dtype): balls in
    view, at the border, behind the camera, around the eye, overlapping or coincident, tiny and large radii,
    K = 1-4, with any camera angle now and then."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_sets):
        K, kind = int(rng.integers(1, 5)), i % 6
        x = rng.uniform(1.0, 8.0, (frames, K))
        if kind == 1:  # about the edge of the 80 degree view, in or out
            ang = np.radians(rng.uniform(30, 50, (frames, K, 2))) * rng.choice([-1, 1], (frames, K, 2))
            pos = np.stack([x, x * np.tan(ang[..., 0]), 1 + x * np.tan(ang[..., 1])], -1)
        elif kind == 2:  # behind the camera or beside it
            pos = np.stack([rng.uniform(-6, 0.7, (frames, K)), *rng.uniform(-3, 3, (2, frames, K))], -1)
        elif kind == 3:  # around the eye (0, 0, 1)
            pos = rng.normal(0, 0.8, (frames, K, 3)) + [0.0, 0.0, 1.0]
        elif kind == 4:  # overlapping, now and then coincident
            pos = rng.uniform([3, -1, 0], [5, 1, 2], (frames, 1, 3)) + rng.normal(0, 0.3, (frames, K, 3))
            if K > 1:
                pos[: frames // 3, 1] = pos[: frames // 3, 0]
        else:
            pos = np.stack([x, rng.uniform(-4, 4, (frames, K)), rng.uniform(-3, 5, (frames, K))], -1)
        wide = rng.random() < 0.2
        pitch, yaw = rng.uniform(-180, 180, (2, frames)) if wide else rng.uniform(-35, 35, (2, frames))
        radius = [np.full(K, 0.5), rng.uniform(0.2, 1.0, K), 10 ** rng.uniform(-4, -1, K), rng.uniform(1, 5, K)][i % 4]
        color = rng.uniform(0, 1, (K, 3)).astype(np.float32)
        out.append(
            (pos, pitch, yaw, radius, color, bool(rng.random() < 0.85), [torch.float32, torch.float64][i % 5 == 0])
        )
    return out


def _draw(scene, cam=C.DEFAULT, **kw) -> torch.Tensor:
    pos, pitch, yaw, radius, color, hull, dtype = scene
    args = (torch.as_tensor(pos), torch.as_tensor(pitch), torch.as_tensor(yaw), torch.as_tensor(radius))
    return R.render(*args, torch.as_tensor(color), BG, cam, hull=hull, dtype=dtype, **kw)


WIDE = C.CameraConfig(width=48, height=24, fov_rad=1.2)


@pytest.mark.parametrize(("frames", "sets", "cam"), [(1, 48, C.DEFAULT), (8, 24, C.DEFAULT), (64, 12, C.DEFAULT),
                                                     (24, 12, WIDE)])  # fmt: skip
def test_box_path_equals_the_all_pixel_path(monkeypatch, frames, sets, cam):
    """Each ball tested on its box of pixels only gives the images of the test on every pixel, bit for bit, in
    small batches (no sure-hit shortcut) and large ones (with it), for every kind of scene."""
    drawn = []
    boxes = R._render_boxes
    monkeypatch.setattr(R, "_render_boxes", lambda *a: drawn.append(boxes(*a)) or drawn[-1])
    for scene in _odd_scenes(sets, seed=frames, frames=frames):
        monkeypatch.setattr(R, "BOX_RAYS", 1 << 62)
        every = _draw(scene, cam, compiled=False)
        monkeypatch.setattr(R, "BOX_RAYS", 0)
        assert torch.equal(_draw(scene, cam, compiled=False), every)
    assert sum(d is not None for d in drawn) >= sets // 4  # the rest fell back: a box too large


compiled = pytest.mark.skipif(R.compiled_unavailable() is not None, reason=f"no render.c: {R.compiled_unavailable()}")


@compiled
@pytest.mark.parametrize(("frames", "sets", "cam"), [(1, 60, C.DEFAULT), (5, 30, C.DEFAULT), (40, 12, C.DEFAULT),
                                                     (300, 6, C.DEFAULT), (24, 12, WIDE)])  # fmt: skip
def test_compiled_equals_torch(frames, sets, cam):
    """render.c draws the torch code's images bit for bit, for every kind of scene, in batches below and above
    the sure-hit shortcut and the boxes (B K P from 1,024 to about 4.9M rays), on a non-square camera too."""
    drawn = 0
    for pos, pitch, yaw, radius, color, _, _ in _odd_scenes(sets, seed=100 + frames, frames=frames):
        scene = (pos, pitch, yaw, radius, color, True, torch.float32)
        mine, theirs = _draw(scene, cam, compiled=True), _draw(scene, cam, compiled=False)
        assert torch.equal(mine, theirs), f"{int((mine != theirs).any(1).sum())} pixels differ"
        drawn += int((theirs != BG).any(1).sum())
    assert drawn > 0.01 * frames * sets * cam.width * cam.height  # the scenes put balls in view


@compiled
def test_compiled_takes_the_lower_index_on_a_tie_and_clips_like_torch():
    """Coincident balls of one radius (equal depths) take the lower index, and balls about the near and far
    planes are clipped as the torch code clips them."""
    for x in (4.0, C.DEFAULT.position[0] + 0.3, 99.7, 100.3):
        pos = np.array([[[x, 0.0, 1.0], [x, 0.0, 1.0], [x + 1e-6, 0.0, 1.0]]])
        scene = (pos, np.zeros(1), np.zeros(1), np.array([0.5, 0.5, 0.5]), RGB[:3], True, torch.float32)
        assert torch.equal(_draw(scene, compiled=True), _draw(scene, compiled=False))


def test_compiled_true_refuses_what_it_cannot_draw(monkeypatch):
    """compiled=True names why render.c cannot draw a call (a true sphere, float64, no library); None then
    draws with torch, the same images as compiled=False."""
    pos, pitch, yaw = np.array([[[4.0, 0.0, 1.0]]]), np.zeros(1), np.zeros(1)
    with pytest.raises(RuntimeError, match="cannot draw"):
        _torch(pos, pitch, yaw, hull=False, compiled=True)
    with pytest.raises(RuntimeError, match="cannot draw"):
        _torch(pos, pitch, yaw, dtype=torch.float64, compiled=True)
    monkeypatch.setattr(R, "LIBRARY", R.native.Library(R.SOURCE, R.FLAGS, "", print, print))
    R.LIBRARY.forget("RuntimeError: no compiler here")
    with pytest.raises(RuntimeError, match="no compiler here"):
        _torch(pos, pitch, yaw, compiled=True)
    np.testing.assert_array_equal(_torch(pos, pitch, yaw), _torch(pos, pitch, yaw, compiled=False))


def test_boxes_hold_every_pixel_whose_ray_meets_the_sphere():
    """_boxes against the line-sphere test in float64 with a radius 1e-6 of the distance larger: no pixel that
    passes it lies outside its ball's box (render's float32 test passes no pixel that this one fails)."""
    for scene in _odd_scenes(60, seed=11, frames=16):
        pos, pitch, yaw, radius = (np.asarray(x, dtype=np.float64) for x in scene[:4])
        cam = C.DEFAULT
        rot = C.rotation(torch.as_tensor(pitch), torch.as_tensor(yaw)).numpy()
        oc = np.einsum("bkj,bji->bki", pos - np.asarray(cam.position), rot)  # camera frame
        first, size = (
            t.numpy() for t in R._boxes(torch.as_tensor(oc, dtype=torch.float32), torch.as_tensor(radius), cam)
        )
        d = R.rays(cam, dtype=torch.float64).numpy()  # (P, 3)
        unit = d / np.linalg.norm(d, axis=1, keepdims=True)
        along = oc @ unit.T  # (B, K, P)
        rho2 = radius**2 + 1e-6 * (oc * oc).sum(-1)
        meets = along**2 >= ((oc * oc).sum(-1) - rho2)[..., None]
        j, i = np.divmod(np.arange(cam.width * cam.height), cam.width)
        inside = ((i >= first[..., :1]) & (i < first[..., :1] + size[..., :1])
                  & (j >= first[..., 1:]) & (j < first[..., 1:] + size[..., 1:]))  # fmt: skip
        assert not (meets & ~inside).any()


def _slow_reference(scene, cam=C.DEFAULT) -> np.ndarray:
    """The images (n, 3, H, W) by a plain float64 numpy ray cast, frame by frame and ball by ball: each pixel
    centre's ray against the 80 planes of each ball's hull (or its RADIUS_SCALE sphere), the nearest entry
    between the clipping planes, the lower index on a tie."""
    pos, pitch, yaw, radius, color, hull, _ = scene
    n, h = R.hull_planes()
    d = R.rays(cam, dtype=torch.float64).numpy()
    imgs = np.empty((len(pos), 3, cam.height, cam.width), dtype=np.float32)
    for b in range(len(pos)):
        world = d @ C.rotation(float(pitch[b]), float(yaw[b])).T  # (P, 3) world rays, depth along the axis
        best, k_best = np.full(len(d), np.inf), np.full(len(d), len(radius))
        for k, (c, r) in enumerate(zip(pos[b] - np.asarray(cam.position), radius)):
            if hull:
                nd, num = world @ n.T, r * h + n @ c  # plane f: t (n . w) <= r h + n . (c - eye)
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = num / nd
                enter = np.where(nd < 0, t, -np.inf).max(1)
                leave = np.where(nd > 0, t, np.where((nd < 0) | (num >= 0), np.inf, -np.inf)).min(1)
                depth = np.where(enter <= leave, enter, np.inf)
            else:
                s = R.RADIUS_SCALE * r
                a, bq, cq = (world * world).sum(1), world @ c, c @ c - s * s
                disc = bq * bq - a * cq
                depth = np.where(disc >= 0, (bq - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
            depth = np.where((depth > R.NEAR) & (depth < R.FAR), depth, np.inf)
            closer = depth < best
            best, k_best = np.where(closer, depth, best), np.where(closer, k, k_best)
        lut = np.concatenate([color, np.full((1, 3), BG, dtype=np.float32)])
        imgs[b] = lut[k_best].T.reshape(3, cam.height, cam.width)
    return imgs


def test_renderer_matches_a_slow_reference():
    """Both paths against an independent float64 ray cast over many seeded scenes: every pixel but a few at
    the silhouettes, where float32 rounding decides (measured: about 1 in 10^5)."""
    same = total = 0
    for frames in (1, 32):  # the all-pixel path, the box path
        for scene in _odd_scenes(24, seed=100 + frames, frames=frames):
            scene = (*scene[:6], torch.float32)
            ref, got = _slow_reference(scene), _draw(scene).numpy()
            eq = np.all(ref == got, axis=1)
            same, total = same + int(eq.sum()), total + eq.size
    assert total > 500_000 and same / total >= 0.9999, f"{total - same} of {total} pixels differ"
