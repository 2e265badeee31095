"""The optional ``simulation`` section: how ``--sim`` (the HIL harness) builds the tank.

Nothing here is read on real hardware. Every key has a default, so a mission
without the section simulates the paper's tank with host agents::

    simulation:
      agents: host                 # host | cpython | micropython | wasm | firmware
      step_ms: 10                  # physics and lockstep step
      site_size_m: [4.5, 3.0]      # tank size; default from the site name
      walls: stop                  # stop | bounce
      restitution: 0.5             # bounce only
      current: {uniform: [0.02, 0.0]}      # vx, vy m/s, or a flow tank along +x:
      # current: {flow_tank: {speed_mps: 0.05, boundary_layer_m: 0.3}}
      disturbance: {sigma: [1.0e-3, 1.0e-3, 6.0e-5], tau_s: 2.0}   # X N, Y N, N N m
      hull: {mass_kg: 0.2}         # HullParams fields (hil_tests.hull_params), absolute values
      hull_spread: false           # true: each boat's hull drawn from hull_params.RANGES
      mocap: {position_noise_m: 0.0003, yaw_noise_rad: 0.002, latency_s: 0.004}
      start: near_initial          # near_initial | [[x, y, yaw], ...] one per boat
      boats:                       # per boat, by name: what differs from the rest
        boat2:
          agents: firmware
          hull: {motor_tau_s: 0.2}
          radio: {api_mode: 0, my16: 0x1234, address: "0013A20040A1B2FF", baud: 115200}
          mocap: undefined         # tracked (default) | undefined: no such rigid body in Motive
      station_radio: {api_mode: 0}  # the station's XBee as it is really set

``boats.NAME.radio`` simulates a misconfigured boat radio: what the module
is really set to, against what the mission believes.
"""


from . import fields as f

AGENT_KINDS = ("host", "cpython", "micropython", "wasm", "firmware")
SITES_M = {"mcoste_tank": (4.5, 3.0)}    # length (x) x width (y), m: the paper's tank
def _hull_fields():
    from hil_tests.hull_params import FIELDS

    return FIELDS
TOP = ("agents", "step_ms", "site_size_m", "walls", "restitution", "current", "disturbance", "hull",
       "hull_spread", "mocap", "start", "boats", "station_radio")
DEFAULTS = {
    "agents": "host", "step_ms": 10, "site_size_m": None, "walls": "stop", "restitution": 0.5,
    "current": None, "hull_spread": False,
    "disturbance": None, "hull": {}, "mocap": {"position_noise_m": 0.0003, "yaw_noise_rad": 0.002,
                                                "latency_s": 0.004},
    "start": "near_initial", "boats": {}, "station_radio": {},
}


def _hull(node):
    """Hull overrides, checked against the hull model's own rules (signs, > 0)."""
    from hil_tests.hull_params import NOMINAL

    out = {}
    m = f.mapping(node, _hull_fields(), what="hull parameters")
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
        return _finish(out, site)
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
    if "restitution" in m:
        out["restitution"] = f.number(m["restitution"], 0, 1, lo_open=True)
    if "current" in m:
        c = m["current"]
        if c.kind == "scalar" and c.value == "none":
            out["current"] = None
        else:
            cm = f.mapping(c, ("uniform", "flow_tank"), what="none, {uniform: [vx, vy]} or "
                           "{flow_tank: {speed_mps: U, boundary_layer_m: d}}")
            if len(cm) != 1:
                raise c.error("give one of uniform or flow_tank")
            if "uniform" in cm:
                vx, vy = (f.number(v, unit="m/s") for v in
                          f.sequence(cm["uniform"], length=2, what="[vx, vy] in m/s"))
                out["current"] = {"uniform": [vx, vy]}
            else:
                ft = f.mapping(cm["flow_tank"], ("speed_mps", "boundary_layer_m"), ("speed_mps",),
                               what="{speed_mps: U, boundary_layer_m: d}")
                out["current"] = {"flow_tank": {
                    "speed_mps": f.number(ft["speed_mps"], unit="m/s"),
                    "boundary_layer_m": f.number(ft["boundary_layer_m"], 0, unit="m")
                    if "boundary_layer_m" in ft else 0.3}}
    if "disturbance" in m:
        d = f.mapping(m["disturbance"], ("sigma", "tau_s"), ("sigma", "tau_s"), what="a disturbance")
        sigma = [f.number(v, 0) for v in f.sequence(d["sigma"], length=3, what="[X_N, Y_N, N_Nm]")]
        out["disturbance"] = {"sigma": sigma, "tau_s": f.number(d["tau_s"], 0, lo_open=True, unit="s")}
    if "hull_spread" in m:
        out["hull_spread"] = f.boolean(m["hull_spread"])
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
            b = f.mapping(child, ("agents", "hull", "radio", "start", "mocap"),
                          what="a boat's simulation settings")
            entry = {}
            if "agents" in b:
                entry["agents"] = f.string(b["agents"], choices=AGENT_KINDS)
            if "hull" in b:
                entry["hull"] = _hull(b["hull"])
            if "radio" in b:
                entry["radio"] = _radio(b["radio"])
            if "mocap" in b:
                entry["mocap"] = f.string(b["mocap"], choices=("tracked", "undefined"))
            if "start" in b:
                entry["start"] = tuple(f.number(v) for v in f.sequence(b["start"], length=3,
                                                                       what="[x_m, y_m, yaw_rad]"))
            out["boats"][name] = entry
    if "station_radio" in m:
        out["station_radio"] = _radio(m["station_radio"])
    return _finish(out, site)


def _finish(out, site):
    """A site without a known size is a problem only when the mission is simulated
    (``flotilla check`` accepts the paper's simulation-only missions): say it then."""
    if out["site_size_m"] is None:
        out["site_problem"] = (f"site {site!r} has no known size: give simulation.site_size_m: "
                               f"[length, width] (known sites: {', '.join(SITES_M)})")
    return out
