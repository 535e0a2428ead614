"""The pinhole camera against the values of docs/model.md, Camera."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from aifpaper import camera as C


def test_focal_length_from_fov():
    assert C.DEFAULT.f == pytest.approx(32 / (2 * math.tan(1.3963 / 2)))
    assert C.DEFAULT.f == pytest.approx(19.0673, abs=1e-4)
    assert C.DEFAULT.c == (16.0, 16.0)


@pytest.mark.parametrize(
    "point, uv",
    [((4, 2.5, 1), (4.0829, 16)), ((4, 1, 1), (11.2332, 16)), ((4, -1, 1), (20.7668, 16)),
     ((4, 1.5, 1), (8.8497, 16)), ((4, -1.5, 1), (23.1503, 16))],
)  # fmt: skip
def test_sanity_projections(point, uv):
    np.testing.assert_allclose(C.project(np.array(point), 0.0, 0.0), uv, atol=1e-4)


def test_pixels_to_angles_sanity():
    pitch, yaw = C.pixels_to_angles(4.0829, 16.0)
    assert pitch == pytest.approx(0.0, abs=1e-9)
    assert yaw == pytest.approx(32.005, abs=1e-3)


def test_frame_conventions():
    # positive yaw turns the view toward +y: a ball on the left (+y) moves toward the centre
    u0 = C.project(np.array([4, 1, 1]), 0, 0)[0]
    u1 = C.project(np.array([4, 1, 1]), 0, 10)[0]
    assert u0 < u1 < 16
    # positive pitch tilts the view down: a ball below the axis moves up toward the centre
    v0 = C.project(np.array([4, 0, 0.5]), 0, 0)[1]
    v1 = C.project(np.array([4, 0, 0.5]), 5, 0)[1]
    assert v0 > v1 > 16
    # turning by the angle pixels_to_angles reports centres the ball (pure yaw case is exact)
    _, yaw = C.pixels_to_angles(*C.project(np.array([4, 2.5, 1]), 0, 0))
    np.testing.assert_allclose(C.project(np.array([4, 2.5, 1]), 0, yaw), [16, 16], atol=1e-9)


@given(st.floats(-10, 42), st.floats(-10, 42))
def test_pixels_angles_round_trip(u, v):
    pitch, yaw = C.pixels_to_angles(u, v)
    u2, v2 = C.angles_to_pixels(pitch, yaw)
    assert u2 == pytest.approx(u, abs=1e-9) and v2 == pytest.approx(v, abs=1e-9)


@given(st.floats(-10, 42), st.floats(-10, 42))
def test_latent_round_trip(u, v):
    px = np.array([u, v])
    np.testing.assert_allclose(C.latent_to_pixels(C.pixels_to_latent(px)), px, atol=1e-12)


def test_latent_units():
    np.testing.assert_allclose(C.pixels_to_latent(np.array([16.0, 0.0, 32.0])), [0.0, -1.0, 1.0])


def test_torch_and_numpy_agree():
    u, v = np.array([3.0, 20.5]), np.array([30.0, 1.0])
    pn, yn = C.pixels_to_angles(u, v)
    pt, yt = C.pixels_to_angles(torch.tensor(u), torch.tensor(v))
    np.testing.assert_allclose(pt.numpy(), pn)
    np.testing.assert_allclose(yt.numpy(), yn)


def test_clip_and_visibility():
    far_left = np.array([4, 20.0, 1])
    np.testing.assert_allclose(C.project(far_left, 0, 0), [-10, 16])
    assert not C.visible(far_left, 0, 0)
    behind = np.array([-4, 0.5, 1.2])
    uv = C.project(behind, 0, 0)
    assert not C.visible(behind, 0, 0)
    # behind the camera, the point goes to the border on its own side, never mirrored into the image
    assert uv[0] == -10 and uv[1] == -10
    assert C.visible(np.array([4, 0, 1]), 0, 0)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"fov_rad": 0.0}, "fov_rad"), ({"fov_rad": math.pi}, "fov_rad"), ({"width": 7}, "width"),
     ({"height": 4}, "height"), ({"fov_rad": float("nan")}, "fov_rad")],
)  # fmt: skip
def test_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        C.CameraConfig(**kwargs)


@pytest.mark.parametrize("point", [(-4, 0, 1), (0, 0, 1), (-4, 1e-14, 1), (-4, 0.5, 1)])
def test_behind_the_camera_is_never_centred(point):
    # directly behind (optical X = Y = 0) once projected to the principal point (16, 16) and counted as centred
    uv = C.project(np.array(point, dtype=float), 0, 0)
    assert np.linalg.norm(uv - np.array(C.DEFAULT.c)) >= 26 and not C.visible(np.array(point, dtype=float), 0, 0)
    assert np.all((uv >= -10) & (uv <= 42))


def test_directly_behind_goes_to_the_clip_maximum():
    np.testing.assert_allclose(C.project(np.array([-4.0, 0.0, 1.0]), 0, 0), [42, 42])
    np.testing.assert_allclose(C.project(np.array([-4.0, 0.5, 1.0]), 0, 0), [-10, 16])  # left of the axis: left


@given(st.floats(-10, -1e-6), st.floats(-4, 4), st.floats(-4, 4), st.floats(-60, 60), st.floats(-60, 60))
def test_behind_property(depth, y, z, pitch, yaw):
    # a point behind the camera's own viewing direction: mirror a point in front through the camera centre
    R = C.rotation(pitch, yaw)
    p = np.asarray(C.DEFAULT.position) + R @ np.array([depth, y, z])
    uv = C.project(p, pitch, yaw)
    assert np.abs(uv - 16).max() >= 26 - 1e-9


def test_inside_is_the_half_open_image_for_numpy_and_torch():
    uv = [[0.0, 0.0], [31.999, 31.999], [32.0, 5.0], [5.0, 32.0], [-1e-9, 5.0], [5.0, -1e-9], [16.0, 16.0]]
    want = [True, True, False, False, False, False, True]
    assert C.inside(np.array(uv)).tolist() == want
    assert C.inside(torch.tensor(uv)).tolist() == want
    wide = C.CameraConfig(width=40)
    assert C.inside(np.array([[35.0, 5.0], [35.0, 35.0]]), wide).tolist() == [True, False]


def test_root_is_torchs_square_root_for_arrays_numbers_and_tensors():
    x = np.random.default_rng(0).uniform(0, 1e4, 30_000)
    ours = C.root(x)
    assert np.array_equal(ours, torch.sqrt(torch.from_numpy(x)).numpy())
    assert np.array_equal(C.root(torch.from_numpy(x)).numpy(), ours)
    assert float(C.root(2.0)) == float(torch.sqrt(torch.tensor(2.0, dtype=torch.float64)))
    assert np.abs(ours - np.sqrt(x)).max() <= np.spacing(np.sqrt(x)).max()  # within an ulp of the exact root


def test_image_plane_places_points_behind_the_camera_alike_in_numpy_and_torch():
    g = np.random.default_rng(1)
    X, Y = g.normal(0, 5, 4000), g.normal(0, 5, 4000)
    Z = -np.abs(g.normal(0, 5, 4000))  # behind the camera: the root's branch
    uv_np, front_np = C.image_plane(X, Y, Z)
    uv_t, front_t = C.image_plane(*(torch.from_numpy(a) for a in (X, Y, Z)))
    assert not front_np.any() and np.array_equal(front_np, front_t.numpy())
    assert np.array_equal(uv_np, uv_t.numpy())
