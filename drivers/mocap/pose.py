"""Motive's axes to the mission's tank frame.

Tank frame (mission schema): x along the tank's long side, y to its left, z up,
metres; yaw in radians, counter-clockwise seen from above, from +x, in (-pi, pi].

Motive streams right-handed coordinates, Y up by default: (x, y_up, z). With
``up_axis="y"`` a Motive point (x, y, z) is the tank point (x, -z, y); this
rotation (det +1) keeps both frames right-handed, so Motive's +x is tank +x
and Motive's +z points to tank -y. With ``up_axis="z"`` (Motive's Z-up
streaming option) the axes are the tank's already.

Yaw is the heading of the rigid body's own +x axis projected on the tank's
horizontal plane: ``atan2(R[1,0], R[0,0])`` of the body's rotation expressed in
tank axes. For a Y-up quaternion (qx, qy, qz, qw) that is
``atan2(2(qy qw - qx qz), 1 - 2(qy^2 + qz^2))``; for Z-up
``atan2(2(qx qy + qz qw), 1 - 2(qy^2 + qz^2))``. Define each boat's rigid body
in Motive with its local +x pointing forward (bow).
"""

import math

UP_AXES = ("y", "z")


def check_up_axis(up_axis):
    if up_axis not in UP_AXES:
        raise ValueError(f"up_axis must be 'y' or 'z', not {up_axis!r}")
    return up_axis


def position_to_tank(position_m, up_axis="y"):
    """(x, y, z) tank metres of a Motive position."""
    x, y, z = position_m
    if check_up_axis(up_axis) == "y":
        return (x, -z, y)
    return (x, y, z)


def quaternion_yaw(orientation, up_axis="y"):
    """Tank-frame yaw (radians) of a Motive quaternion (qx, qy, qz, qw).

    NaN when the quaternion is zero or not finite. The quaternion is
    normalised first, so a slightly denormalised float32 one is fine.
    """
    qx, qy, qz, qw = orientation
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not math.isfinite(norm) or norm < 1e-9:
        return math.nan
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    if check_up_axis(up_axis) == "y":
        r10 = 2.0 * (qy * qw - qx * qz)      # = -R_motive[2, 0]
    else:
        r10 = 2.0 * (qx * qy + qz * qw)      # = R_motive[1, 0]
    return math.atan2(r10, r00)


def tank_to_motive(x_m, y_m, yaw_rad, up_axis="y", height_m=0.0):
    """(position, quaternion) Motive would stream for a body at tank (x, y, yaw).

    The inverse of the mapping above, for the virtual server and simulators:
    a pure yaw about the up axis.
    """
    s, c = math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)
    if check_up_axis(up_axis) == "y":
        return (x_m, height_m, -y_m), (0.0, s, 0.0, c)
    return (x_m, y_m, height_m), (0.0, 0.0, s, c)
