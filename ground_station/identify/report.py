"""From the fitted parameters to hull parameters, and how they are printed.

The fit (:mod:`.fit`, :mod:`.refine`) gives every force in units of
``k_fwd``: the motion alone cannot tell a hull from one with every mass,
damping and thrust multiplied by the same constant. One force has to be
measured to fix that scale: the thrust of one propeller at full command,
``thrust_fwd_n`` (a bollard pull on a spring balance); every mass, damping
and the reverse thrust is multiplied by it. Lengths and times
(``thruster_arm_m``, ``skeg_x_m``, ``motor_tau_s``) do not depend on it.

m11, m22 and m33 are rigid-body plus added mass: no motion separates the two.
The split uses the dry mass if given (``mass_kg``), else Fossen's rule of
thumb ``X_udot = -0.1 m`` (m = m11 / 1.1); ``I_z`` always follows
``N_rdot = -1.7 I_z`` (I_z = m33 / 2.7). Standard errors are the spread of
Gaussian draws from the fit's covariance pushed through the same formulas;
the calibration itself is taken as exact.

The printed groups are the scale-free combinations (forces per unit mass),
among them the two sway/yaw sums a boat going forward shows directly: the
sway coefficient of ``u r``, ``(Y_s x_s - m11)/m22``, and the yaw
coefficient of ``u v``, ``(Y_s x_s - (m22 - m11))/m33``. Coriolis and skeg
are told apart only through the other balances (and by turning astern).
"""

from __future__ import annotations

import math

import numpy as np

from hil_tests.hull_params import FIELDS, NOMINAL, HullParams

from .fit import PARAMS

POORLY = 0.10    # relative standard error above which a value is "poorly determined"


GROUPS = ("m22/m11", "X_u/m11", "X_uu/m11", "k_fwd/m11", "k_rev/m11",
          "Y_v/m22", "Y_vv/m22", "Y_s/m22", "(Y_s*x_s-m11)/m22",
          "N_r/m33", "N_rr/m33", "arm*k_fwd/m33", "(Y_s*x_s-m22+m11)/m33", "Y_s*x_s^2/m33")


def groups(v):
    """Scale-free groups from parameter rows ``v`` (..., 14, refine.PARAMS order, forces per k_fwd)."""
    p = {name: np.asarray(v, dtype=float)[..., i] for i, name in enumerate(PARAMS)}
    m11, m22, m33, ysx = p["m11"], p["m22"], p["m33"], p["y_s"] * p["x_s"]
    vals = (m22 / m11, p["x_u"] / m11, p["x_uu"] / m11, 1.0 / m11, p["k_rev"] / m11,
            p["y_v"] / m22, p["y_vv"] / m22, p["y_s"] / m22, (ysx - m11) / m22,
            p["n_r"] / m33, p["n_rr"] / m33, p["arm"] / m33, (ysx - m22 + m11) / m33, ysx * p["x_s"] / m33)
    return dict(zip(GROUPS, vals))


def physical(v, thrust_fwd_n, mass_kg=None):
    """Hull quantities from parameter rows ``v`` (..., 14). Returns a dict of arrays."""
    p = {name: np.asarray(v, dtype=float)[..., i] for i, name in enumerate(PARAMS)}
    k = float(thrust_fwd_n)
    m11, m22, m33 = p["m11"] * k, p["m22"] * k, p["m33"] * k
    mass = m11 / 1.1 if mass_kg is None else np.full_like(m11, float(mass_kg))
    iz = m33 / 2.7
    return {
        "m11_kg": m11, "m22_kg": m22, "m33_kgm2": m33,
        "mass_kg": mass, "inertia_z_kgm2": iz,
        "x_udot_kg": mass - m11, "y_vdot_kg": mass - m22, "n_rdot_kgm2": iz - m33,
        "x_u": p["x_u"] * k, "x_uu": p["x_uu"] * k, "y_v": p["y_v"] * k, "y_vv": p["y_vv"] * k,
        "n_r": p["n_r"] * k, "n_rr": p["n_rr"] * k,
        "thrust_fwd_n": np.full_like(m11, k), "thrust_rev_n": p["k_rev"] * k,
        "thruster_arm_m": p["arm"], "motor_tau_s": p["motor_tau_s"],
        "skeg_lift_n_s2pm2": p["y_s"] * k, "skeg_x_m": p["x_s"],
    }


def summary(fit, run, thrust_fwd_n, scale_given, mass_kg=None, arm_m=None, base=NOMINAL):
    """Everything the command prints, as plain data (also the --json output)."""
    est, boot = physical(fit.values, thrust_fwd_n, mass_kg), physical(fit.boot, thrust_fwd_n, mass_kg)
    se = {k: float(np.std(v, ddof=1)) for k, v in boot.items()}
    g, gb = groups(fit.values), groups(fit.boot)
    fixed = {"thrust_fwd_n": "given" if scale_given else "assumed"}
    if arm_m is not None:
        fixed["thruster_arm_m"] = "given"
    if mass_kg is not None:
        fixed["mass_kg"] = "given"
    ref = fit.refined
    return {
        "run": run.source, "boat": run.boat, "rows": fit.rows, "duration_s": fit.duration_s,
        "frame_dt_s": fit.frame_dt_s, "window_frames": fit.window, "replicas": int(fit.boot.shape[0]),
        "surge_fit": {"r2": fit.surge["r2"], "motor_tau_s": fit.surge["tau_s"]},
        "output_error": {"windows": ref.windows, "iterations": ref.nfev,
                         "rms_position_m": ref.rms[0], "rms_yaw_rad": ref.rms[1],
                         "noise_position_m": ref.noise[0], "noise_yaw_rad": ref.noise[1]},
        "groups": {name: {"value": float(g[name]), "se": float(np.std(gb[name], ddof=1))} for name in GROUPS},
        "params": {name: {"value": float(est[name]), "se": 0.0 if name in fixed else se[name]}
                   for name in est},
        "fixed": fixed,
        "split": "mass_kg given" if mass_kg is not None else "Fossen: X_udot = -0.1 m, N_rdot = -1.7 I_z",
        "m33_from": ("the thrust moment with the measured arm" if arm_m is not None else
                     "the sway-yaw coupling (Munk and skeg moments)"),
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
    oe = summ["output_error"]
    tau = summ["params"]["motor_tau_s"]
    lines = [
        f"identify: {summ['run']}: boat {summ['boat']}: {summ['duration_s']:.1f} s of tracked poses "
        f"({summ['rows']} rows, frames {1000 * summ['frame_dt_s']:.2f} ms, fit window "
        f"{summ['window_frames']} frames = {summ['window_frames'] * summ['frame_dt_s']:.2f} s)",
        f"surge equation-error fit: R^2 {summ['surge_fit']['r2']:.4f}, motor lag "
        f"{summ['surge_fit']['motor_tau_s']:.4g} s (the start)",
        f"output-error fit: {oe['windows']} windows, {oe['iterations']} iterations, rms residual "
        f"{1000 * oe['rms_position_m']:.2f} mm / {1000 * oe['rms_yaw_rad']:.2f} mrad against mocap noise "
        f"{1000 * oe['noise_position_m']:.2f} mm / {1000 * oe['noise_yaw_rad']:.2f} mrad "
        "(a residual well above the noise means the model does not fit this boat)",
        f"motor lag: motor_tau_s = {tau['value']:.4g} +- {tau['se']:.2g} s",
        f"standard errors: window-clustered covariance, {summ['replicas']} draws",
        "",
        "what the motion determines (forces per unit mass; no calibration involved):",
        f"  {'group':<24}{'value':>12}{'+-1 se':>11}{'rel':>8}",
    ]
    g = summ["groups"]
    for name in GROUPS:
        v, s = g[name]["value"], g[name]["se"]
        lines.append(f"  {name:<24}{v:12.5g}{s:11.2g}{100 * _rel(v, s):7.1f}%" + _flag(v, s))
    p = summ["params"]
    scale = p["thrust_fwd_n"]["value"]
    lines += [
        "",
        f"scale: thrust_fwd_n = {scale:.4g} N per propeller at full command, "
        + ("given (--thrust-fwd-n)" if summ["fixed"]["thrust_fwd_n"] == "given" else
           "ASSUMED (the nominal hull's): measure a bollard pull and pass --thrust-fwd-n; every force, "
           "mass and damping below scales with it"),
        f"m33 from {summ['m33_from']}; mass and added mass split: {summ['split']}",
        "",
        f"  {'parameter':<16}{'value':>12}{'+-1 se':>11}{'rel':>8}",
    ]
    for name in ("m11_kg", "m22_kg", "m33_kgm2") + tuple(f for f in FIELDS if f in p):
        v, s = p[name]["value"], p[name]["se"]
        tag = f"  {summ['fixed'][name]}" if name in summ["fixed"] else _flag(v, s)
        lines.append(f"  {name:<16}{v:12.5g}{s:11.2g}{100 * _rel(v, s):7.1f}%" + tag)
    lines += ["", "paste into the site's boat model:", yaml_snippet(summ)]
    return "\n".join(lines)
