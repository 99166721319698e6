"""The pinhole footprint and the design → robot-frame mapping."""

import math

import numpy as np
import pytest

from raptor.footprint.camera import (
    CameraModel,
    Mount,
    camera_pose_robot,
    footprint_camera,
    footprint_robot,
    polygon_area,
)

PAPER = (-0.1499, -0.0999, 0.0002, 0.685)


def test_paper_optimum_is_the_known_trapezoid():
    fp = footprint_camera(CameraModel(), PAPER[3])
    near, far = fp[:, 0].min(), fp[:, 0].max()
    assert near == pytest.approx(0.051, abs=5e-4)
    assert far == pytest.approx(0.499, abs=5e-4)
    far_edge = fp[np.isclose(fp[:, 0], far)]
    near_edge = fp[np.isclose(fp[:, 0], near)]
    assert np.ptp(far_edge[:, 1]) == pytest.approx(0.488, abs=5e-4)
    # narrower than the paper's wedge base b = 0.497 m, and a trapezoid, not a triangle
    assert np.ptp(near_edge[:, 1]) == pytest.approx(0.206, abs=1e-3)


@pytest.mark.parametrize("beta", [0.0, 0.2, 0.45, 0.687])
def test_far_edge_is_the_papers_l(beta):
    cam = CameraModel()
    fp = footprint_camera(cam, beta)
    assert fp[:, 0].max() == pytest.approx(cam.height_m * math.tan(beta + cam.fov_rad / 2))


def test_nadir_view_is_a_square_centred_under_the_camera():
    cam = CameraModel()
    fp = footprint_camera(cam, 0.0)
    half = cam.height_m * math.tan(cam.fov_rad / 2)
    assert np.abs(fp).max(axis=0) == pytest.approx([half, half])
    assert polygon_area(fp) == pytest.approx((2 * half) ** 2)


def test_aspect_narrows_the_vertical_axis():
    cam = CameraModel(aspect=4 / 3)
    fp = footprint_camera(cam, 0.0)
    assert np.ptp(fp[:, 1]) / np.ptp(fp[:, 0]) == pytest.approx(4 / 3)


def test_mapping_of_the_design_onto_the_robot_frame():
    # paper y points backwards: y = −0.1 puts the camera 0.1 m forward; x is to the left
    assert camera_pose_robot((0.05, -0.1, 0.3, 0.5)) == (0.1, 0.05, 0.3)
    cam = CameraModel()
    base = footprint_robot(cam, (0.0, 0.0, 0.0, 0.5))
    moved = footprint_robot(cam, (0.05, -0.1, 0.0, 0.5))
    assert moved - base == pytest.approx(np.tile([0.1, 0.05], (len(base), 1)))
    # positive yaw turns the view to the left, like a positive x (the paper's l·sin α + x)
    yawed = footprint_robot(cam, (0.0, 0.0, 0.4, 0.5))
    assert yawed[:, 1].mean() > 0.05
    assert footprint_robot(cam, Mount(0.0, 0.0, 0.0, 0.5)) == pytest.approx(base)


def test_counter_clockwise_and_convex():
    fp = footprint_robot(CameraModel(), (0.1, -0.05, 0.7, 0.6))
    d = np.roll(fp, -1, axis=0) - fp
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    assert (cross > 0).all()


def test_horizon_in_view_is_clipped_at_max_range():
    cam = CameraModel(max_range_m=1.5)
    fp = footprint_camera(cam, 1.3)          # β + θ/2 > π/2: the upper image sees the sky
    assert len(fp) >= 3
    assert np.hypot(fp[:, 0], fp[:, 1]).max() <= 1.5 + 1e-9
    assert fp[:, 0].min() == pytest.approx(cam.height_m * math.tan(1.3 - cam.fov_rad / 2))


def test_looking_at_the_sky_sees_nothing():
    assert len(footprint_camera(CameraModel(fov_rad=0.5), math.pi / 2 + 0.3)) == 0


@pytest.mark.parametrize("kw", [{"fov_rad": 0.0}, {"fov_rad": math.pi}, {"height_m": 0.0},
                                {"aspect": -1.0}, {"max_range_m": 0.0}])
def test_bad_camera_is_refused(kw):
    with pytest.raises(ValueError):
        CameraModel(**kw)
