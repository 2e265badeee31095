"""Motive axes -> tank frame: positions and yaw, checked against rotation matrices."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.mocap.natnet import frame_to_tank
from drivers.mocap.pose import position_to_tank, quaternion_yaw, tank_to_motive
from drivers.natnet.frame import FrameOfData, RigidBodySample

# Tank axes expressed in Motive axes. Y-up: tank x = Motive x, tank y = Motive -z, tank z = Motive y.
MOTIVE_TO_TANK = {"y": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), "z": np.eye(3)}


def quat_about(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    s = math.sin(angle / 2)
    return (*(axis * s), math.cos(angle / 2))


def rot(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def reference_yaw(q, up_axis):
    """Heading of the body's +x axis in tank axes, from the full rotation matrix."""
    q = np.asarray(q) / np.linalg.norm(q)
    body_x_tank = MOTIVE_TO_TANK[up_axis] @ rot(q) @ np.array([1.0, 0, 0])
    return math.atan2(body_x_tank[1], body_x_tank[0])


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def test_positions():
    assert position_to_tank((1.0, 2.0, 3.0), "y") == (1.0, -3.0, 2.0)
    assert position_to_tank((1.0, 2.0, 3.0), "z") == (1.0, 2.0, 3.0)
    assert np.linalg.det(MOTIVE_TO_TANK["y"]) == pytest.approx(1.0)   # right-handed both sides


@pytest.mark.parametrize("deg", [0, 30, 90, 135, 180, -45, -90, -179])
def test_rotation_about_motive_up_is_yaw(deg):
    a = math.radians(deg)
    assert angle_diff(quaternion_yaw(quat_about((0, 1, 0), a), "y"), a) < 1e-9
    assert angle_diff(quaternion_yaw(quat_about((0, 0, 1), a), "z"), a) < 1e-9


def test_quarter_turn_points_the_bow_to_tank_y():
    """Y-up: +90 deg about Motive +y takes body +x to Motive -z, which is tank +y."""
    q = quat_about((0, 1, 0), math.pi / 2)
    bow_motive = rot(q) @ np.array([1.0, 0, 0])
    assert np.allclose(bow_motive, [0, 0, -1])
    assert quaternion_yaw(q, "y") == pytest.approx(math.pi / 2)
    assert position_to_tank(tuple(bow_motive), "y") == pytest.approx((0, 1, 0))


def test_rotations_about_horizontal_axes_leave_heading_alone():
    # Rolling about the body's own forward axis does not change where the bow points.
    for up, fwd in (("y", (1, 0, 0)), ("z", (1, 0, 0))):
        assert quaternion_yaw(quat_about(fwd, 0.4), up) == pytest.approx(0.0, abs=1e-12)
    # Pitch about Motive z (horizontal when y is up) tilts the bow but keeps its heading.
    assert quaternion_yaw(quat_about((0, 0, 1), 0.3), "y") == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.sampled_from(["y", "z"]))
def test_matches_rotation_matrix_for_tilted_bodies(yaw, pitch, roll, up):
    """yaw, then a small tilt: formula equals the heading computed from the matrix."""
    up_axis_motive = (0, 1, 0) if up == "y" else (0, 0, 1)
    side_motive = (0, 0, 1) if up == "y" else (0, 1, 0)
    q = quat_mul(quat_mul(quat_about(up_axis_motive, yaw), quat_about(side_motive, pitch)),
                 quat_about((1, 0, 0), roll))
    assert np.allclose(rot(q), rot(quat_about(up_axis_motive, yaw)) @ rot(quat_about(side_motive, pitch))
                       @ rot(quat_about((1, 0, 0), roll)))
    assert angle_diff(quaternion_yaw(q, up), reference_yaw(q, up)) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), st.sampled_from(["y", "z"]))
def test_tank_to_motive_inverts(x, y, yaw, up):
    pos, q = tank_to_motive(x, y, yaw, up)
    tx, ty, tz = position_to_tank(pos, up)
    assert (tx, ty, tz) == pytest.approx((x, y, 0.0))
    assert angle_diff(quaternion_yaw(q, up), yaw) < 1e-9


def test_scaled_quaternion_and_bad_quaternions():
    q = quat_about((0, 1, 0), 1.0)
    assert quaternion_yaw(tuple(2.5 * c for c in q), "y") == pytest.approx(1.0)
    assert math.isnan(quaternion_yaw((0.0, 0.0, 0.0, 0.0)))
    assert math.isnan(quaternion_yaw((math.nan, 0.0, 0.0, 1.0)))
    with pytest.raises(ValueError):
        quaternion_yaw(q, "x")


def test_frame_to_tank_validity():
    good = RigidBodySample(1, (1.0, 0.5, -2.0), quat_about((0, 1, 0), 0.5), 0.0, 1)
    lost = RigidBodySample(2, (1.0, 0.5, -2.0), quat_about((0, 1, 0), 0.5), 0.0, 0)
    broken = RigidBodySample(3, (1.0, 0.5, -2.0), (0.0, 0.0, 0.0, 0.0), 0.0, 1)
    frame = frame_to_tank(FrameOfData(5, (good, lost, broken), timestamp_s=1.25), "y", received_s=9.0)
    assert frame.frame_number == 5 and frame.received_s == 9.0
    p = frame.poses[1]
    assert (p.x_m, p.y_m, p.t_s, p.valid) == (1.0, 2.0, 1.25, True)
    assert p.yaw_rad == pytest.approx(0.5)
    assert frame.poses[2].valid is False and frame.poses[3].valid is False
