"""From the fitted groups to hull parameters, and how they are printed.

The groups (:mod:`.fit`) are forces per unit mass: the motion alone cannot
tell a hull from one with every mass, damping and thrust multiplied by the
same constant. One force has to be measured to fix that scale: the thrust of
one propeller at full command, ``thrust_fwd_n`` (a bollard pull on a spring
balance). Then, with ``K = thrust_fwd_n``::

    m11 = K / (k_fwd/m11)         X_u, X_uu, thrust_rev_n = group * m11
    m22 = (m22/m11) * m11         Y_v, Y_vv = group * m22
    m33 = m22 / (m22/m33)         (the Munk and skeg moments; or, with a measured
                                   arm, m33 = arm K / (arm*k_fwd/m33))
    N_r, N_rr = group * m33       thruster_arm_m = (arm*k_fwd/m33) m33 / K
    skeg_lift_n_s2pm2 = (Y_s/m22) m22,   skeg_x_m = (Y_s*x_s/m22) / (Y_s/m22)

m11, m22 and m33 are rigid-body plus added mass: no motion separates the two.
The split uses the dry mass if given (``mass_kg``), else Fossen's rule of
thumb ``X_udot = -0.1 m`` (m = m11 / 1.1); ``I_z`` always follows
``N_rdot = -1.7 I_z`` (I_z = m33 / 2.7). Standard errors are the spread of
the bootstrap refits, pushed through the same formulas; the calibration
itself is taken as exact.
"""

from __future__ import annotations

import math

import numpy as np

from hil_tests.hull_params import FIELDS, NOMINAL, HullParams

from .fit import GROUPS

POORLY = 0.10    # relative standard error above which a value is "poorly determined"


def physical(g, thrust_fwd_n, mass_kg=None, arm_m=None):
    """Hull quantities from group rows ``g`` (..., 14: 13 groups then tau). Returns a dict of arrays."""
    g = np.asarray(g, dtype=float)
    a = {name: g[..., i] for i, name in enumerate(GROUPS)}
    k = float(thrust_fwd_n)
    m11 = k / a["k_fwd/m11"]
    m22 = a["m22/m11"] * m11
    if arm_m is None:
        m33 = m22 / a["m22/m33"]
        arm = a["arm*k_fwd/m33"] * m33 / k
    else:
        m33 = arm_m * k / a["arm*k_fwd/m33"]
        arm = np.full_like(m33, float(arm_m))
    mass = m11 / 1.1 if mass_kg is None else np.full_like(m11, float(mass_kg))
    iz = m33 / 2.7
    return {
        "m11_kg": m11, "m22_kg": m22, "m33_kgm2": m33,
        "mass_kg": mass, "inertia_z_kgm2": iz,
        "x_udot_kg": mass - m11, "y_vdot_kg": mass - m22, "n_rdot_kgm2": iz - m33,
        "x_u": a["X_u/m11"] * m11, "x_uu": a["X_uu/m11"] * m11,
        "y_v": a["Y_v/m22"] * m22, "y_vv": a["Y_vv/m22"] * m22,
        "n_r": a["N_r/m33"] * m33, "n_rr": a["N_rr/m33"] * m33,
        "thrust_fwd_n": np.full_like(m11, k), "thrust_rev_n": a["k_rev/m11"] * m11,
        "thruster_arm_m": arm, "motor_tau_s": g[..., -1],
        "skeg_lift_n_s2pm2": a["Y_s/m22"] * m22, "skeg_x_m": a["Y_s*x_s/m22"] / a["Y_s/m22"],
    }


def summary(fit, run, thrust_fwd_n, scale_given, mass_kg=None, arm_m=None, base=NOMINAL):
    """Everything the command prints, as plain data (also the --json output)."""
    point = np.r_[fit.groups, fit.tau_s]
    est, boot = physical(point, thrust_fwd_n, mass_kg, arm_m), physical(fit.boot, thrust_fwd_n, mass_kg, arm_m)
    se = {k: float(np.std(v, ddof=1)) for k, v in boot.items()}
    gse = np.std(fit.boot, axis=0, ddof=1)
    fixed = {"thrust_fwd_n": "given" if scale_given else "assumed"}
    if arm_m is not None:
        fixed["thruster_arm_m"] = "given"
    if mass_kg is not None:
        fixed["mass_kg"] = "given"
    return {
        "run": run.source, "boat": run.boat, "rows": fit.rows, "duration_s": fit.duration_s,
        "frame_dt_s": fit.frame_dt_s, "window_frames": fit.window, "blocks": fit.blocks,
        "replicas": int(fit.boot.shape[0]), "r2": fit.r2,
        "groups": {name: {"value": float(v), "se": float(s)}
                   for name, v, s in zip(GROUPS + ("motor_tau_s",), point, gse)},
        "params": {name: {"value": float(est[name]), "se": 0.0 if name in fixed else se[name]}
                   for name in est},
        "fixed": fixed,
        "split": "mass_kg given" if mass_kg is not None else "Fossen: X_udot = -0.1 m, N_rdot = -1.7 I_z",
        "m33_from": "thruster_arm_m given" if arm_m is not None else "Munk and skeg moments",
        # fields the motion does not determine (the contact radius, anything the hull model
        # grows later): the base hull's values, said so in the snippet
        "not_identified": {name: float(getattr(base, name)) for name in FIELDS if name not in est},
    }


def _rel(v, s):
    return s / abs(v) if v else math.inf


def _flag(v, s):
    return "  poorly determined" if _rel(v, s) > POORLY else ""


def hull_params(summ):
    """The identified hull as HullParams (raises ValueError if it is not a valid hull)."""
    p = summ["params"]
    values = {name: p[name]["value"] for name in FIELDS if name in p}
    values.update(summ["not_identified"])
    return HullParams(**values).validate()


def yaml_snippet(summ):
    p = summ["params"]
    lines = ["simulation:", "  hull:"]
    for name in FIELDS:
        if name in summ["not_identified"]:
            lines.append(f"    {name}: {summ['not_identified'][name]:.5g}".ljust(40)
                         + "# not identified: the nominal hull's")
            continue
        v, s = p[name]["value"], p[name]["se"]
        note = summ["fixed"][name] if name in summ["fixed"] else f"+- {s:.2g}" + _flag(v, s)
        if name in ("inertia_z_kgm2", "n_rdot_kgm2") or (
                name in ("mass_kg", "x_udot_kg", "y_vdot_kg") and "mass_kg" not in summ["fixed"]):
            note += "; split by rule of thumb"
        lines.append(f"    {name}: {v:.5g}".ljust(40) + f"# {note}")
    return "\n".join(lines)


def render(summ):
    r2 = summ["r2"]
    g = summ["groups"]
    tau = g["motor_tau_s"]
    lines = [
        f"identify: {summ['run']}: boat {summ['boat']}: {summ['duration_s']:.1f} s of tracked poses "
        f"({summ['rows']} rows, frames {1000 * summ['frame_dt_s']:.2f} ms, fit window "
        f"{summ['window_frames']} frames = {summ['window_frames'] * summ['frame_dt_s']:.2f} s)",
        f"fit: R^2 surge {r2['surge']:.3f}, sway {r2['sway']:.3f}, yaw {r2['yaw']:.3f}; standard errors from "
        f"{summ['replicas']} block-bootstrap refits ({summ['blocks']} blocks of 2 s)",
        f"motor lag: motor_tau_s = {tau['value']:.4g} +- {tau['se']:.2g} s",
        "",
        "what the motion determines (forces per unit mass; no calibration involved):",
        f"  {'group':<16}{'value':>12}{'+-1 se':>11}{'rel':>8}",
    ]
    for name in GROUPS:
        v, s = g[name]["value"], g[name]["se"]
        lines.append(f"  {name:<16}{v:12.5g}{s:11.2g}{100 * _rel(v, s):7.1f}%" + _flag(v, s))
    p = summ["params"]
    scale = p["thrust_fwd_n"]["value"]
    lines += [
        "",
        f"scale: thrust_fwd_n = {scale:.4g} N per propeller at full command, "
        + ("given (--thrust-fwd-n)" if summ["fixed"]["thrust_fwd_n"] == "given" else
           "ASSUMED (the nominal hull's): measure a bollard pull and pass --thrust-fwd-n; every force, "
           "mass and damping below scales with it"),
        f"m33 from the {summ['m33_from']}; mass and added mass split: {summ['split']}",
        "",
        f"  {'parameter':<16}{'value':>12}{'+-1 se':>11}{'rel':>8}",
    ]
    for name in ("m11_kg", "m22_kg", "m33_kgm2") + tuple(f for f in FIELDS if f in p):
        v, s = p[name]["value"], p[name]["se"]
        tag = f"  {summ['fixed'][name]}" if name in summ["fixed"] else _flag(v, s)
        lines.append(f"  {name:<16}{v:12.5g}{s:11.2g}{100 * _rel(v, s):7.1f}%" + tag)
    lines += ["", "paste into the site's boat model:", yaml_snippet(summ)]
    return "\n".join(lines)
