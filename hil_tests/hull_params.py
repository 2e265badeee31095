"""Hull parameters of the simulated boat: every value, where it comes from, and its range.

The paper's boats are miniature ASVs of about 0.25 m with two thrusters. No
hydrodynamic model of that exact hull is published, so the nominal hull is
CyberShip II (Skjetne, Smogeli and Fossen, "Modeling, identification, and
adaptive maneuvering of CyberShip II", Modeling, Identification and Control
25(1), 2004: a 1:70 model supply ship, L = 1.255 m, m = 23.8 kg,
I_z = 1.76 kg m^2) scaled to L = 0.25 m by Froude similarity at the same
water density, with scale factor ``lam = 0.25 / 1.255``:

=====================  ==========  =========================================
quantity               exponent    why
=====================  ==========  =========================================
length                 lam         geometric
velocity               lam^0.5     Froude number u / sqrt(g L) kept
time                   lam^0.5     length / velocity
mass, force            lam^3       same density: volume
moment of inertia      lam^5       mass * length^2
X_u, Y_v (N s/m)       lam^2.5     force / velocity
X_uu, Y_vv (N s2/m2)   lam^2       force / velocity^2
N_r (N m s)            lam^4.5     moment / rate (rate ~ lam^-0.5)
N_rr (N m s2)          lam^5       moment / rate^2
=====================  ==========  =========================================

Added mass is not scaled from CyberShip II but follows the rules of thumb in
Fossen's Handbook of Marine Craft Hydrodynamics (2011, sec. 6.4):
``X_udot = -0.1 m``, ``Y_vdot = -1.5 m``, ``N_rdot = -1.7 I_z``.

The thrusters are chosen, not scaled: each gives twice the thrust that
would hold the Froude-scaled equivalent of CyberShip II's 1 m/s
(``1.0 * lam^0.5 = 0.446 m/s``), 16 mN, so the boat tops out at 0.67 m/s and
has the yaw authority to circle 0.1 m (a twin-thruster hull steers only by
the thrust difference over the short lever arm); reverse thrust is 60 % of forward (a fixed-pitch propeller run
backwards); the thrusters sit 0.06 m either side of the centre line (a
0.25 m x 0.14 m hull); the motor lag is 0.1 s (a small brushed motor with a
propeller). Contact radius 0.125 m: half the length.

The skeg is chosen too. Scaled CyberShip II with these added masses is
directionally unstable: the Munk moment ``-(m22 - m11) u v`` exceeds what the
Froude-scaled sway and yaw damping restore (the straight-line stability
determinant is about -1e-2 at top speed), so a 0.1 % thrust imbalance ends in
a spin on the spot. Small twin-thruster boats carry a skeg for exactly this
reason. Its side force is that of a slender low-aspect-ratio fin on a
reflection plane (the hull bottom), Jones' slender-wing lift
``L = (pi/2) rho s^2 U^2 alpha`` (R. T. Jones, NACA Report 835, 1946; lift
depends on the span only), doubled by the reflection: with the flow's side
slip ``alpha = (v + x_s r) / |u|`` at the skeg, ``F = Y_s |u| (v + x_s r)``
with ``Y_s = -(1/2) rho pi s^2``. A 0.04 m deep skeg 0.07 m aft gives
``Y_s = -2.51 N s^2/m^2``, enough to make every hull of ``RANGES`` straight-line
stable at every speed (:func:`straight_line_margin` > 0), and no further
aft: each centimetre aft adds yaw damping ``Y_s x_s^2 |u|`` the thrusters
must overcome to turn.

``RANGES`` gives, per field, the (low, high) the robustness tests sweep: the
spread between hulls built to one drawing, wet or dry, with a battery more
or less, plus a margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

# --- CyberShip II (Skjetne et al. 2004), SI units ---------------------------------
CS2_LENGTH_M = 1.255
CS2_MASS_KG = 23.8
CS2_INERTIA_Z_KGM2 = 1.76
CS2_X_U = -0.72253          # N s/m
CS2_X_UU = -1.32742         # N s^2/m^2   (X_|u|u)
CS2_Y_V = -0.88965
CS2_Y_VV = -36.47287        # (Y_|v|v)
CS2_N_R = -1.900            # N m s
CS2_N_RR = -0.750           # N m s^2     (N_|r|r)
CS2_TOP_SPEED_MPS = 1.0

LENGTH_M = 0.25
SCALE = LENGTH_M / CS2_LENGTH_M       # lam = 0.1992
THRUST_FACTOR = 2.0                   # thrusters twice what the scaled top speed needs
RHO_WATER = 1000.0                    # kg/m^3, fresh water
SKEG_SPAN_M = 0.04                    # skeg depth below the hull
SKEG_X_M = -0.07                      # skeg 0.07 m aft of the centre of gravity


def _damping(u, xu, xuu):
    return -(xu * u + xuu * abs(u) * u)


@dataclass(frozen=True)
class HullParams:
    """One hull. Signs as Fossen writes them: added-mass and damping
    derivatives are negative; thrust coefficients are positive newtons at
    full propeller speed."""

    mass_kg: float
    inertia_z_kgm2: float
    x_udot_kg: float
    y_vdot_kg: float
    n_rdot_kgm2: float
    x_u: float            # N s/m
    x_uu: float           # N s^2/m^2
    y_v: float
    y_vv: float
    n_r: float            # N m s
    n_rr: float           # N m s^2
    thrust_fwd_n: float   # thrust of one propeller at n = +1, N
    thrust_rev_n: float   # at n = -1 (magnitude), N
    thruster_arm_m: float  # lateral offset of each thruster from the centre line
    motor_tau_s: float    # first-order propeller speed lag
    hull_radius_m: float  # contact radius (walls, other boats)
    skeg_lift_n_s2pm2: float = 0.0   # Y_s: skeg side force per |u| (v + x_s r), N s^2/m^2 (<= 0)
    skeg_x_m: float = 0.0            # x_s: skeg position along the hull, m (< 0: aft)

    def validate(self):
        bad = []
        for name in ("mass_kg", "inertia_z_kgm2", "thrust_fwd_n", "thrust_rev_n",
                     "thruster_arm_m", "motor_tau_s", "hull_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                bad.append(f"{name} = {v} (must be > 0)")
        for name in ("x_udot_kg", "y_vdot_kg", "n_rdot_kgm2", "x_u", "x_uu", "y_v", "y_vv",
                     "n_r", "n_rr", "skeg_lift_n_s2pm2", "skeg_x_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v <= 0):
                bad.append(f"{name} = {v} (Fossen's sign: must be <= 0)")
        if self.x_u == 0 and self.x_uu == 0 or self.n_r == 0 and self.n_rr == 0:
            bad.append("surge and yaw need some damping")
        if bad:
            raise ValueError("hull parameters: " + "; ".join(bad))
        return self

    def top_speed_mps(self):
        """Steady surge speed with both propellers at +1 (bisection on the damping)."""
        lo, hi = 0.0, 10.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if _damping(mid, self.x_u, self.x_uu) < 2 * self.thrust_fwd_n:
                lo = mid
            else:
                hi = mid
        return lo

    def spin_rate_rps(self):
        """Steady yaw rate turning on the spot (left -1, right +1), rad/s."""
        torque = self.thruster_arm_m * (self.thrust_fwd_n + self.thrust_rev_n)
        a, b = -self.n_rr, -self.n_r
        if a == 0:
            return torque / b
        return (-b + math.sqrt(b * b + 4 * a * torque)) / (2 * a)

    def with_(self, **changes):
        return replace(self, **changes)


def _nominal():
    lam = SCALE
    m = CS2_MASS_KG * lam ** 3
    iz = CS2_INERTIA_Z_KGM2 * lam ** 5
    xu, xuu = CS2_X_U * lam ** 2.5, CS2_X_UU * lam ** 2
    top = CS2_TOP_SPEED_MPS * lam ** 0.5
    thrust = THRUST_FACTOR * _damping(top, xu, xuu) / 2.0
    return HullParams(
        mass_kg=m, inertia_z_kgm2=iz,
        x_udot_kg=-0.1 * m, y_vdot_kg=-1.5 * m, n_rdot_kgm2=-1.7 * iz,
        x_u=xu, x_uu=xuu,
        y_v=CS2_Y_V * lam ** 2.5, y_vv=CS2_Y_VV * lam ** 2,
        n_r=CS2_N_R * lam ** 4.5, n_rr=CS2_N_RR * lam ** 5,
        thrust_fwd_n=thrust, thrust_rev_n=0.6 * thrust,
        thruster_arm_m=0.06, motor_tau_s=0.1, hull_radius_m=0.125,
        skeg_lift_n_s2pm2=-0.5 * RHO_WATER * math.pi * SKEG_SPAN_M ** 2, skeg_x_m=SKEG_X_M).validate()


def straight_line_margin(p, u_mps):
    """Straight-line (sway-yaw) stability margin at surge speed ``u_mps``: > 0 stable.

    The determinant of the linearised sway-yaw system about straight motion at
    u = U (it is stable when positive, the trace being negative). The skeg's
    lift goes with ``|u|``: astern (U < 0) the fin leads and the Munk moment
    changes sign with U while the skeg's does not."""
    m11, m22 = p.mass_kg - p.x_udot_kg, p.mass_kg - p.y_vdot_kg
    ys, xs = p.skeg_lift_n_s2pm2 * abs(u_mps), p.skeg_x_m
    a11 = p.y_v + ys
    a12 = -m11 * u_mps + ys * xs
    a21 = -(m22 - m11) * u_mps + ys * xs
    a22 = p.n_r + ys * xs * xs
    return a11 * a22 - a12 * a21


NOMINAL = _nominal()

# (low, high) multipliers of the nominal value, except motor_tau_s and
# thrust_rev_n, given as absolute seconds and as a fraction of thrust_fwd_n
RANGES = {
    "mass_kg": (0.8, 1.25),
    "inertia_z_kgm2": (0.7, 1.4),
    "x_u": (0.5, 2.0),
    "x_uu": (0.7, 1.4),
    "y_v": (0.5, 2.0),
    "y_vv": (0.7, 1.4),
    "n_r": (0.5, 2.0),
    "n_rr": (0.7, 1.4),
    "thrust_fwd_n": (0.8, 1.2),
    "thrust_rev_n": (0.4, 0.8),      # fraction of thrust_fwd_n
    "thruster_arm_m": (0.85, 1.15),
    "motor_tau_s": (0.05, 0.3),      # seconds
    "skeg_lift_n_s2pm2": (0.9, 1.1),   # a part cut to a drawing: little spread
    "skeg_x_m": (0.95, 1.05),
}


def sample(rng, base=NOMINAL):
    """A hull drawn uniformly from RANGES (a seeded numpy Generator)."""
    ch = {}
    for name, (lo, hi) in RANGES.items():
        ch[name] = float(rng.uniform(lo, hi))
    out = {}
    for name, f in ch.items():
        if name == "motor_tau_s":
            out[name] = f
        elif name == "thrust_rev_n":
            continue
        else:
            out[name] = getattr(base, name) * f
    # added mass follows the mass and inertia drawn (Fossen's rules of thumb)
    out["x_udot_kg"] = -0.1 * out["mass_kg"]
    out["y_vdot_kg"] = -1.5 * out["mass_kg"]
    out["n_rdot_kgm2"] = -1.7 * out["inertia_z_kgm2"]
    out["thrust_rev_n"] = out["thrust_fwd_n"] * ch["thrust_rev_n"]
    return replace(base, **out).validate()


def corners(base=NOMINAL):
    """Hulls at the extremes that matter most to guidance: light/heavy,
    little/much damping, weak/strong thrust, slow/fast motors."""
    out = []
    for sm in (0, 1):          # mass and inertia low / high
        for sd in (0, 1):      # damping low / high
            for st in (0, 1):  # thrust low / high
                for tau in RANGES["motor_tau_s"]:
                    ch = {}
                    for name in ("mass_kg", "inertia_z_kgm2"):
                        ch[name] = getattr(base, name) * RANGES[name][sm]
                    for name in ("x_u", "x_uu", "y_v", "y_vv", "n_r", "n_rr", "skeg_lift_n_s2pm2",
                                 "skeg_x_m"):
                        ch[name] = getattr(base, name) * RANGES[name][sd]
                    ch["thrust_fwd_n"] = base.thrust_fwd_n * RANGES["thrust_fwd_n"][st]
                    ch["thrust_rev_n"] = ch["thrust_fwd_n"] * RANGES["thrust_rev_n"][st]
                    ch["motor_tau_s"] = tau
                    ch["x_udot_kg"] = -0.1 * ch["mass_kg"]
                    ch["y_vdot_kg"] = -1.5 * ch["mass_kg"]
                    ch["n_rdot_kgm2"] = -1.7 * ch["inertia_z_kgm2"]
                    out.append(replace(base, **ch).validate())
    return out


FIELDS = tuple(f.name for f in fields(HullParams))
