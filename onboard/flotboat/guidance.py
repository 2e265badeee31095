"""Circle guidance and thrust mixing for a differential-drive boat (floats, SI units).

Course law (vector field for a circle of radius R around (cx, cy), turning
``direction`` +1 counter-clockwise / -1 clockwise seen from above, z up):

    course = bearing_from_centre + direction * (pi/2 + atan(k (d - R) / R))

Far from the circle it points at the centre (GO), on it along the tangent
(CIRCLE).  Yaw-rate command = feed-forward direction * v / R (on the circle)
+ heading gain * wrapped course error, limited.  Speed is cut by
cos(course error) so the boat turns before it runs.
"""

import math


from flotboat import config as C

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_pi(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + _PI) % _TWO_PI - _PI


def circle_command(x, y, yaw, cx, cy, radius, direction, speed, feed_forward):
    """(speed m/s, yaw rate rad/s, distance to centre m) towards / along the circle."""
    dx = x - cx
    dy = y - cy
    dist = math.sqrt(dx * dx + dy * dy)
    bearing = math.atan2(dy, dx)
    k = C.ORBIT_GAIN_PERMILLE / 1000.0
    course = bearing + direction * (_PI / 2 + math.atan(k * (dist - radius) / radius))
    err = wrap_pi(course - yaw)
    v = speed * math.cos(err)
    if v < 0.0:
        v = 0.0
    rate = C.HEADING_GAIN_PERMILLE / 1000.0 * err
    if feed_forward:
        rate += direction * v / radius
    lim = C.MAX_YAW_RATE_MRADPS / 1000.0
    if rate > lim:
        rate = lim
    elif rate < -lim:
        rate = -lim
    return v, rate, dist


def _dead_band(t):
    if -C.DEAD_BAND_PERMILLE < t < C.DEAD_BAND_PERMILLE:
        return 0
    return t


def mix(speed, yaw_rate):
    """(left, right) thrust in per mille for a speed (m/s) and yaw rate (rad/s).

    Yaw has priority: when |forward| + |turn| exceeds full thrust the forward
    part is cut, so the turn is kept.  Results within the dead band become 0.
    """
    fwd = speed * 1000.0 / C.FULL_SPEED_MMPS
    turn = yaw_rate * 1000.0 / C.FULL_YAW_RATE_MRADPS
    if turn > 1.0:
        turn = 1.0
    elif turn < -1.0:
        turn = -1.0
    room = 1.0 - abs(turn)
    if fwd > room:
        fwd = room
    elif fwd < -room:
        fwd = -room
    m = C.MAX_THRUST_PERMILLE
    left = int(round((fwd - turn) * m))
    right = int(round((fwd + turn) * m))
    return _dead_band(left), _dead_band(right)
