"""Circle guidance and thrust mixing for a differential-drive boat (floats, SI units).

The boat knows only its own pose (x, y m, yaw rad) from the pose relay; a
``Guidance`` object keeps the little state the laws need: estimates of the
yaw rate and of the velocity over ground (filtered differencing of poses),
a bounded integral of the radial error and the circle-speed governor.

Course law (vector field for a circle of radius R around (cx, cy), turning
``direction`` +1 counter-clockwise / -1 clockwise seen from above, z up)::

    course = bearing_from_centre + direction * (pi/2 + atan(k e / R) + I)
    I = bounded integral of Ki k e / R dt      (e = d - R; counted only while
                                               circling inside the capture
                                               band and the turn is not
                                               saturated: anti-windup)

Far from the circle it points at the centre (GO), on it along the tangent
(CIRCLE).  The hull carries a skeg, so it is straight-line stable and its
drift angle on a circle is a few degrees: the integral takes it up.

Speed: along the circle ``CIRCLE_SPEED_PER_SQRT_M * sqrt(R)`` (a turn's yaw
damping grows with the speed, so the speed a given differential thrust
holds on a circle grows as sqrt(R)), at most ``CIRCLE_SPEED_MMPS`` and the
command's speed, times the governor's share (below).  In transit at most
``GO_SPEED_MMPS``, ramping down to the circle speed approaching the circle
(``GO_SLOWDOWN_PER_S`` per metre of |e|) so that the boat arrives slow
enough to brake; scaled by cos^3 of the heading error (turn first, then run).

Governor: while circling, a differential thrust demand above
``TURN_SHARE_PERMILLE`` of what the mixer can give lowers the circle speed's
share at ``GOVERNOR_DOWN_PER_S``, and it recovers at
``GOVERNOR_UP_PER_S`` otherwise: a hull with less yaw authority than the
nominal one circles slower instead of sliding off its circle.

Yaw: wanted rate = feed-forward direction * v / R (near the circle) + heading
gain * heading error, limited; the differential force asked is the nominal
hull's steady-state map of that rate at the estimated surge speed plus rate
damping on the estimated yaw rate (a PD on the heading).  Surge: the
steady-state map of the speed wanted plus a proportional term on the
estimated surge speed (so that it brakes).

Mixer: forces are in units of one thruster's full forward thrust.  Thrust is
k n|n| (n the propeller command), so the command for a force is a square
root; reverse thrust is REVERSE_THRUST_PERMILLE of forward; the ESC's own
dead band is skipped (ESC_DEAD_BAND_PERMILLE).  Surge has priority (see mix_forces).
"""

import math

from flotboat import config as C

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_pi(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + _PI) % _TWO_PI - _PI


def _clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


def circle_speed(radius, speed):
    """Speed along a circle of ``radius`` m (m/s) before the governor: the
    command's ``speed`` (0: default) limited by the schedule."""
    top = C.CIRCLE_SPEED_MMPS / 1000.0
    if speed > 0.0 and speed < top:
        top = speed
    sched = C.CIRCLE_SPEED_PER_SQRT_M / 1000.0 * math.sqrt(radius)
    return sched if sched < top else top


def surge_force(v):
    """Both thrusters' force (units of one full forward thrust) holding speed v m/s."""
    s = v * 1000.0 / C.FULL_SPEED_MMPS
    lin = C.SURGE_DRAG_LINEAR_PERMILLE / 1000.0
    return 2.0 * (lin * s + (1.0 - lin) * s * abs(s))


def yaw_force(r, u):
    """Differential force (right - left, units of one full forward thrust)
    holding yaw rate r rad/s at surge speed u m/s: the spin-on-the-spot map
    plus the skeg's yaw damping, which grows with the speed."""
    s = r * 1000.0 / C.SPIN_RATE_MRADPS
    lin = C.YAW_DRAG_LINEAR_PERMILLE / 1000.0
    return ((1.0 + C.REVERSE_THRUST_PERMILLE / 1000.0) * (lin * s + (1.0 - lin) * s * abs(s))
            + C.YAW_SKEG_DAMPING_MILLI / 1000.0 * abs(u) * r)


def _permille(f):
    """Per-mille command for a force f (units of one full forward thrust)."""
    if f >= 0.0:
        n = math.sqrt(f)
    else:
        n = -math.sqrt(-f * 1000.0 / C.REVERSE_THRUST_PERMILLE)
    if n == 0.0:
        return 0
    db = C.ESC_DEAD_BAND_PERMILLE
    m = C.MAX_THRUST_PERMILLE
    t = db + abs(n) * (m - db)
    if t > m:
        t = m
    t = int(t + 0.5)
    if t < C.DEAD_BAND_PERMILLE:
        return 0
    return t if n > 0.0 else -t


def mix(speed, yaw_rate):
    """(left, right) per mille holding a speed (m/s) and a yaw rate (rad/s) on
    the nominal hull (the steady-state map alone, no feedback)."""
    return mix_forces(surge_force(speed), yaw_force(yaw_rate, speed))


def _surge_clamped(fwd):
    rev = C.REVERSE_THRUST_PERMILLE / 1000.0
    return _clamp(fwd, -2.0 * rev, 2.0)


def turn_room(fwd):
    """Largest |differential force| both thrusters can add to a surge force
    ``fwd`` (each side gets fwd/2 -+ turn/2 and must stay within [-reverse, 1])."""
    rev = C.REVERSE_THRUST_PERMILLE / 1000.0
    fwd = _surge_clamped(fwd)
    room = 2.0 - fwd
    if fwd + 2.0 * rev < room:
        room = fwd + 2.0 * rev
    return room


def mix_forces(fwd, turn):
    """(left, right) per mille for a surge force and a differential force
    (units of one full forward thrust).  The surge force has priority (a hull
    turning at full differential thrust still surges forward, since reverse
    thrust is weaker, and must not be driven onto or past the circle): the
    turn is cut to turn_room(fwd)."""
    room = turn_room(fwd)
    fwd = _surge_clamped(fwd)
    turn = _clamp(turn, -room, room)
    return _permille(0.5 * (fwd - turn)), _permille(0.5 * (fwd + turn))


class Guidance:
    """State of the circle controller of one boat (estimates, integral, governor)."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget the pose history, the integral and the governor."""
        self.have = False
        self.px = self.py = self.pyaw = 0.0
        self.fx = self.fy = 0.0      # low-passed position, m
        self.vx = self.vy = 0.0      # velocity over ground, m/s
        self.rate = 0.0              # yaw rate, rad/s
        self.integ = 0.0             # course offset integrated from the radial error, rad
        self.share = 1.0             # governor: share of the scheduled circle speed

    def new_task(self):
        """A new go command: the integral starts from zero (the governor keeps
        what it learnt about the hull)."""
        self.integ = 0.0

    def observe(self, x, y, yaw, dt):
        """A new pose ``dt`` seconds after the previous one."""
        if not self.have or not 0.0 < dt <= C.POSE_GAP_RESET_MS / 1000.0:
            self.have = True
            self.px, self.py, self.pyaw = x, y, yaw
            self.fx, self.fy = x, y
            self.vx = self.vy = self.rate = 0.0
            return
        a = dt / (C.RATE_FILTER_MS / 1000.0 + dt)
        self.rate += a * (wrap_pi(yaw - self.pyaw) / dt - self.rate)
        b = dt / (C.VELOCITY_FILTER_MS / 1000.0 + dt)
        fx = self.fx + b * (x - self.fx)
        fy = self.fy + b * (y - self.fy)
        self.vx += b * ((fx - self.fx) / dt - self.vx)
        self.vy += b * ((fy - self.fy) / dt - self.vy)
        self.fx, self.fy = fx, fy
        self.px, self.py, self.pyaw = x, y, yaw

    def command(self, cx, cy, radius, direction, speed, circling, dt):
        """(left, right) per mille and the distance to the centre (m) for the
        last observed pose; ``dt`` s since the previous command."""
        x, y, yaw = self.px, self.py, self.pyaw
        dx = x - cx
        dy = y - cy
        dist = math.sqrt(dx * dx + dy * dy)
        err_r = dist - radius
        band = C.CAPTURE_BAND_MM / 1000.0
        k = C.ORBIT_GAIN_PERMILLE / 1000.0
        course = math.atan2(dy, dx) + direction * (_PI / 2 + math.atan(k * err_r / radius) + self.integ)
        herr = wrap_pi(course - yaw)
        u = self.vx * math.cos(yaw) + self.vy * math.sin(yaw)
        vc = circle_speed(radius, speed) * self.share
        if circling:
            v = vc
        else:
            top = C.GO_SPEED_MMPS / 1000.0
            if speed > 0.0 and speed < top:
                top = speed
            v = vc + C.GO_SLOWDOWN_PER_S / 1000.0 * abs(err_r)
            if v > top:
                v = top
            if v < vc:
                v = vc
        cos_e = math.cos(herr)
        v = v * cos_e * cos_e * cos_e if cos_e > 0.0 else 0.0   # turn first, then run
        rate = C.HEADING_GAIN_PERMILLE / 1000.0 * herr
        if abs(err_r) < 2.0 * band:
            rate += direction * v / radius
        rlim = C.MAX_YAW_RATE_MRADPS / 1000.0
        rate = _clamp(rate, -rlim, rlim)
        turn = yaw_force(rate, u) + C.RATE_GAIN_PERMILLE / 1000.0 * (rate - self.rate)
        fwd = surge_force(v) + C.SPEED_GAIN_PERMILLE / 1000.0 * (v - u)
        if circling:
            room = turn_room(fwd)
            if abs(turn) > C.TURN_SHARE_PERMILLE / 1000.0 * room:   # near saturation: slow down
                self.share -= C.GOVERNOR_DOWN_PER_S / 1000.0 * dt
            else:
                self.share += C.GOVERNOR_UP_PER_S / 1000.0 * dt
            self.share = _clamp(self.share, C.GOVERNOR_MIN_PERMILLE / 1000.0, 1.0)
            if -band < err_r < band and abs(turn) < room:   # saturated: the integral holds
                lim = C.INTEGRAL_LIMIT_MRAD / 1000.0
                self.integ = _clamp(self.integ + C.INTEGRAL_GAIN_PERMILLE / 1000.0 * k * err_r / radius * dt,
                                    -lim, lim)
        left, right = mix_forces(fwd, turn)
        return left, right, dist
