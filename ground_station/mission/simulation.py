"""The optional ``simulation`` section: how ``--sim`` (the HIL harness) builds the tank.

Nothing here is read on real hardware. Every key has a default, so a mission
without the section simulates the paper's tank with host agents::

    simulation:
      agents: host                 # host | cpython | micropython | wasm | firmware
      step_ms: 10                  # physics and lockstep step
      site_size_m: [4.5, 3.0]      # tank size; default from the site name
      walls: stop                  # stop | bounce
      current: {velocity_mps: [0.02, 0.0]}          # uniform, or
      # current: {flow_mps: 0.05, boundary_m: 0.3}  # flow tank: along +x, slower by the side walls
      disturbance: {force_std_n: 0.001, moment_std_nm: 0.00005, correlation_s: 2.0}
      hull: {mass_kg: 0.2}         # HullParams fields (hil_tests.hull_params), absolute values
      mocap: {position_noise_m: 0.0003, yaw_noise_rad: 0.002, latency_s: 0.004}
      start: near_initial          # near_initial | [[x, y, yaw], ...] one per boat
      boats:                       # per boat, by name: what differs from the rest
        boat2:
          agents: firmware
          hull: {motor_tau_s: 0.2}
          radio: {api_mode: 0, my16: 0x1234, address: "0013A20040A1B2FF", baud: 115200}

``boats.NAME.radio`` simulates a misconfigured boat radio: what the module
is really set to, against what the mission believes.
"""

import math

from . import fields as f

AGENT_KINDS = ("host", "cpython", "micropython", "wasm", "firmware")
SITES_M = {"mcoste_tank": (4.5, 3.0)}    # the paper's tank
HULL_FIELDS = ("mass_kg", "inertia_z_kgm2", "x_udot_kg", "y_vdot_kg", "n_rdot_kgm2", "x_u", "x_uu",
               "y_v", "y_vv", "n_r", "n_rr", "thrust_fwd_n", "thrust_rev_n", "thruster_arm_m",
               "motor_tau_s", "hull_radius_m")
TOP = ("agents", "step_ms", "site_size_m", "walls", "current", "disturbance", "hull", "mocap",
       "start", "boats")
DEFAULTS = {
    "agents": "host", "step_ms": 10, "site_size_m": None, "walls": "stop", "current": None,
    "disturbance": None, "hull": {}, "mocap": {"position_noise_m": 0.0003, "yaw_noise_rad": 0.002,
                                                "latency_s": 0.004},
    "start": "near_initial", "boats": {},
}


def _hull(node):
    """Hull overrides, checked against the hull model's own rules (signs, > 0)."""
    from hil_tests.hull_params import NOMINAL

    out = {}
    m = f.mapping(node, HULL_FIELDS, what="hull parameters")
    for key, child in m.items():
        out[key] = f.number(child)
    try:
        NOMINAL.with_(**out).validate()
    except ValueError as err:
        bad = next((k for k in m if k in str(err)), None)
        raise (m[bad] if bad else node).error(str(err).replace("hull parameters: ", "")) from None
    return out


def _radio(node):
    m = f.mapping(node, ("api_mode", "my16", "address", "baud", "channel", "pan_id"),
                  what="the boat radio's real settings")
    out = {}
    if "api_mode" in m:
        out["api_mode"] = f.integer(m["api_mode"], 0, 2, what="0, 1 or 2")
    for key, hi in (("my16", 0xFFFF), ("channel", 0x1A), ("pan_id", 0xFFFF)):
        if key in m:
            out[key] = f.integer(m[key], 0, hi)
    if "address" in m:
        out["address"] = int(f.string(m["address"], r"[0-9A-Fa-f]{16}", "16 hex digits"), 16)
    if "baud" in m:
        out["baud"] = f.integer(m["baud"], 1200, 1_000_000, what="a baud rate")
    return out


def read_simulation(node, site, boat_names, n_boats):
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in DEFAULTS.items()}
    out["site_size_m"] = SITES_M.get(site)
    if node is None:
        return _finish(out, None, site)
    m = f.mapping(node, TOP, what="the simulation section")
    if "agents" in m:
        out["agents"] = f.string(m["agents"], choices=AGENT_KINDS)
    if "step_ms" in m:
        out["step_ms"] = f.integer(m["step_ms"], 1, 50, what="a step in milliseconds (1..50)")
    if "site_size_m" in m:
        w, h = (f.number(v, 0, lo_open=True, unit="m")
                for v in f.sequence(m["site_size_m"], length=2, what="[width, height] in metres"))
        out["site_size_m"] = (w, h)
    if "walls" in m:
        out["walls"] = f.string(m["walls"], choices=("stop", "bounce"))
    if "current" in m:
        c = f.mapping(m["current"], ("velocity_mps", "flow_mps", "boundary_m"), what="a current")
        if "velocity_mps" in c and "flow_mps" in c:
            raise c["flow_mps"].error("give velocity_mps (uniform) or flow_mps (flow tank), not both")
        if "velocity_mps" in c:
            vx, vy = (f.number(v, unit="m/s") for v in f.sequence(c["velocity_mps"], length=2))
            out["current"] = {"velocity_mps": (vx, vy)}
        elif "flow_mps" in c:
            out["current"] = {"flow_mps": f.number(c["flow_mps"], unit="m/s"),
                              "boundary_m": f.number(c["boundary_m"], 0, unit="m")
                              if "boundary_m" in c else 0.3}
        else:
            raise m["current"].error("must give velocity_mps: [vx, vy] or flow_mps")
    if "disturbance" in m:
        d = f.mapping(m["disturbance"], ("force_std_n", "moment_std_nm", "correlation_s"),
                      what="a disturbance")
        out["disturbance"] = {
            "force_std_n": f.number(d["force_std_n"], 0, unit="N") if "force_std_n" in d else 0.0,
            "moment_std_nm": f.number(d["moment_std_nm"], 0, unit="N m") if "moment_std_nm" in d else 0.0,
            "correlation_s": f.number(d["correlation_s"], 0, lo_open=True, unit="s")
            if "correlation_s" in d else 2.0}
    if "hull" in m:
        out["hull"] = _hull(m["hull"])
    if "mocap" in m:
        mm = f.mapping(m["mocap"], ("position_noise_m", "yaw_noise_rad", "latency_s"), what="mocap")
        for key, unit in (("position_noise_m", "m"), ("yaw_noise_rad", "rad"), ("latency_s", "s")):
            if key in mm:
                out["mocap"][key] = f.number(mm[key], 0, unit=unit)
    if "start" in m:
        s = m["start"]
        if s.kind == "scalar":
            out["start"] = f.string(s, choices=("near_initial",))
        else:
            rows = f.sequence(s, length=n_boats, what=f"one [x, y, yaw] per boat ({n_boats})")
            out["start"] = [tuple(f.number(v) for v in f.sequence(r, length=3, what="[x_m, y_m, yaw_rad]"))
                            for r in rows]
    if "boats" in m:
        for name, child in f.keyed(m["boats"], "boat names to their settings").items():
            if name not in boat_names:
                raise child.error(f"{name!r} is not a boat of team.boats{f.suggestion(name, boat_names)}",
                                  at_key=True)
            b = f.mapping(child, ("agents", "hull", "radio", "start"), what="a boat's simulation settings")
            entry = {}
            if "agents" in b:
                entry["agents"] = f.string(b["agents"], choices=AGENT_KINDS)
            if "hull" in b:
                entry["hull"] = _hull(b["hull"])
            if "radio" in b:
                entry["radio"] = _radio(b["radio"])
            if "start" in b:
                entry["start"] = tuple(f.number(v) for v in f.sequence(b["start"], length=3,
                                                                       what="[x_m, y_m, yaw_rad]"))
            out["boats"][name] = entry
    return _finish(out, m, site)


def _finish(out, m, site):
    if out["site_size_m"] is None:
        where = m["site_size_m"] if m and "site_size_m" in m else None
        problem = (f"site {site!r} has no known size: give simulation.site_size_m: [width, height] "
                   f"(known sites: {', '.join(SITES_M)})")
        out["site_problem"] = problem if where is None else None
    for v in out["site_size_m"] or ():
        if not math.isfinite(v):
            raise ValueError("site size")
    return out
