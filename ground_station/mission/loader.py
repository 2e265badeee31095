"""Load and validate a mission file: ``load_mission(path) -> Mission``.

Every problem raises :class:`~ground_station.errors.MissionError`, rendered
``FILE:LINE: field: problem`` at the line of the offending value (the line of
the enclosing mapping when a required key is missing). The schema reference
for users is ``docs/missions.md``.
"""

import math
from collections import deque

from . import fields as f
from .allocation import read_allocation
from .coefficients import check_target_held, read_beta, read_gains
from .radios import assign_boats, check_radio_budgets, read_radios
from .sections import read_bus, read_daemon, read_mocap, read_radio
from .simulation import read_simulation
from .switching import read_switching
from .types import Boat, Mission, Task
from .yamltree import parse_file, parse_text

TOP_KEYS = (
    "name", "site", "duration_s", "circle_radius_m", "tasks", "graph", "team",
    "initial", "target", "target_tolerance", "gains", "beta", "mocap", "radio", "radios", "bus",
    "simulation", "daemon", "switching",
)
REQUIRED = ("name", "site", "duration_s", "tasks", "graph", "team", "initial", "target", "gains")
DEFAULT_CIRCLE_RADIUS_M = 0.25
DEFAULT_TARGET_TOLERANCE = 1.0

IDENT = r"[a-z0-9_-]+"
TASK_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
BOAT_NAME = r"[A-Za-z0-9_-]+"
XBEE_BROADCAST = 0xFFFF
# Far beyond any fleet (the soak runs 1,000 boats); above it the counts and the
# master-equation sizes stop being numbers a computer can hold.
MAX_ROBOTS = 1_000_000


def load_mission(path, text=None):
    """Parse, validate and build the :class:`Mission` in the YAML file at ``path`` (or in
    ``text``, named ``path`` in errors and as the mission's source: a recorded mission)."""
    root = parse_file(path) if text is None else parse_text(text, str(path))
    top = f.mapping(root, TOP_KEYS, REQUIRED, what="a mapping of mission keys")
    name = f.string(top["name"], IDENT, "an identifier of a-z, 0-9, _ and -")
    site = f.string(top["site"], IDENT, "an identifier of a-z, 0-9, _ and -")
    duration = f.number(top["duration_s"], 0, lo_open=True, unit="s")
    radius = DEFAULT_CIRCLE_RADIUS_M
    if "circle_radius_m" in top:
        radius = f.number(top["circle_radius_m"], 0, lo_open=True, unit="m")
    tasks = read_tasks(top["tasks"], radius)
    names = [t.name for t in tasks]
    edges = read_graph(top["graph"], names)
    n_robots, boats, boat_nodes = read_team(top["team"])
    shared = read_radio(top.get("radio"))
    radios, radio_items = read_radios(top.get("radio"), top.get("radios"), shared)
    assign_boats(boats, boat_nodes, radios, radio_items, top["team"], n_robots)
    initial = read_allocation(top["initial"], names, n_robots)
    target = read_allocation(top["target"], names, n_robots)
    tolerance = DEFAULT_TARGET_TOLERANCE
    if "target_tolerance" in top:
        tolerance = f.number(top["target_tolerance"], 0, unit="robots")
    K, gain_source, gain_design = read_gains(top["gains"], names, edges, target)
    check_target_held(K, edges, names, target, tolerance, top["target"], top["gains"])
    beta, beta_rule = read_beta(top.get("beta"), names, edges)
    mission = Mission(
        source=str(path),
        name=name,
        site=site,
        tasks=tuple(tasks),
        edges=tuple(edges),
        n_robots=n_robots,
        boats=tuple(boats),
        initial=initial,
        target=target,
        K=K,
        gain_source=gain_source,
        gain_design=gain_design,
        beta=beta,
        beta_rule=beta_rule,
        circle_radius_m=radius,
        duration_s=duration,
        mocap=read_mocap(top.get("mocap")),
        radio={k: v for k, v in radios[0].items() if k != "index"},
        radios=radios,
        bus=read_bus(top.get("bus")),
        daemon=read_daemon(top.get("daemon")),
        simulation=read_simulation(top.get("simulation"), site, [b.name for b in boats],
                                   len(boats) or n_robots),
        raw=root.plain(),
        target_tolerance=tolerance,
        switching=read_switching(top.get("switching"), tasks, edges, n_robots),
    )
    check_radio_budgets(mission, radio_items)     # each radio of a radios list within its budget
    return mission


def read_tasks(node, radius):
    """Tasks in file order; names unique, positions finite, circles not overlapping."""
    tasks = []
    # one task has nothing to allocate and no edge to switch on (the model needs a
    # connected graph of at least two tasks; design and simulate used to crash on it)
    for item in f.sequence(node, min_len=2, what="a list of at least two tasks"):
        m = f.mapping(item, ("name", "position_m"), ("name", "position_m"),
                      what="a task {name: ..., position_m: [x, y]}")
        name = f.string(m["name"], TASK_NAME, "a task name (letters, digits, _; not starting with a digit)")
        for k, other in enumerate(tasks):
            if other.name == name:
                raise m["name"].error(f"duplicate task name {name!r} (also tasks[{k}])")
        pos = f.sequence(m["position_m"], length=2, what="[x, y] in metres")
        xy = tuple(f.number(p, unit="m") for p in pos)
        for other in tasks:
            d = math.dist(xy, other.position_m)
            if d < 2 * radius:
                raise m["position_m"].error(
                    f"{name} is {d:.3g} m from {other.name}: circles of radius {radius:g} m overlap "
                    f"(tasks must be at least {2 * radius:g} m apart)")
        tasks.append(Task(name=name, position_m=xy))
    return tasks


def read_graph(node, names):
    """Undirected edges as sorted (i, j), i < j; the graph must connect every task."""
    edges, first = [], {}
    for item in f.sequence(node, what="a list of edges [task, task]"):
        pair = f.sequence(item, length=2, what="an edge [task, task]")
        ij = []
        for p in pair:
            nm = f.string(p)
            if nm not in names:
                raise p.error(f"unknown task {nm!r}{f.suggestion(nm, names)}")
            ij.append(names.index(nm))
        if ij[0] == ij[1]:
            raise item.error(f"self-loop: {names[ij[0]]} is joined to itself")
        e = tuple(sorted(ij))
        if e in first:
            raise item.error(f"duplicate edge {names[e[0]]}-{names[e[1]]} (first on line {first[e]})")
        first[e] = item.line
        edges.append(e)
    adj = {i: set() for i in range(len(names))}
    for i, j in edges:
        adj[i].add(j)
        adj[j].add(i)
    seen, queue = {0}, deque([0])
    while queue:
        for v in adj[queue.popleft()] - seen:
            seen.add(v)
            queue.append(v)
    cut = [i for i in range(len(names)) if i not in seen]
    if cut:
        raise node.error(f"graph is not connected: {names[cut[0]]} cannot be reached from {names[0]}")
    return sorted(edges)


def read_team(node):
    """(N, boats, boat nodes): N given, or the number of boats listed (both: they must agree)."""
    m = f.mapping(node, ("N", "boats"), what="a mapping with N or boats")
    if not m:
        raise node.error("needs N (number of robots) or boats (a list of boats)")
    boats = read_boats(m["boats"]) if "boats" in m else []
    nodes = list(m["boats"].value) if "boats" in m else []
    if "N" not in m:
        return len(boats), boats, nodes
    n = f.integer(m["N"], 1, MAX_ROBOTS, what="a whole number of robots (>= 1)")
    if boats and n != len(boats):
        raise m["N"].error(f"N is {n} but {len(boats)} boats are listed")
    return n, boats, nodes


def read_boats(node):
    keys = ("name", "system_id", "xbee_address", "rigid_body_id")
    boats, seen = [], {k: {} for k in keys}
    for i, item in enumerate(f.sequence(node, min_len=1, what="a list of boats")):
        m = f.mapping(item, keys + ("radio",), keys,
                      what="a boat {name, system_id, xbee_address, rigid_body_id[, radio]}")
        name = f.string(m["name"], BOAT_NAME, "a boat name (letters, digits, _ and -)")
        sysid = f.integer(m["system_id"], 1, 254, what="a MAVLink system id (integer 1..254)")
        addr_node = m["xbee_address"]
        if addr_node.kind == "scalar" and isinstance(addr_node.value, int) and not isinstance(addr_node.value, bool):
            raise addr_node.error('must be quoted text of 16 hex digits, e.g. "0013A20040A1B2C1" '
                                  "(unquoted digits are read as a number)")
        text = f.string(addr_node, r"[0-9A-Fa-f]{16}", "16 hex digits (the 64-bit XBee address)")
        addr = int(text, 16)
        if addr == XBEE_BROADCAST:
            raise addr_node.error(f"{text} is the XBee broadcast address, not a boat")
        rb = f.integer(m["rigid_body_id"], 1, 2**31 - 1, what="a Motive rigid-body id (integer >= 1)")
        for key, value, shown in (("name", name, name), ("system_id", sysid, sysid),
                                  ("xbee_address", addr, text), ("rigid_body_id", rb, rb)):
            if value in seen[key]:
                raise m[key].error(f"duplicate {key} {shown} (also boats[{seen[key][value]}])")
            seen[key][value] = i
        radio = f.integer(m["radio"], 0, what="a radio index (0 = the first of radios)") \
            if "radio" in m else 0
        boats.append(Boat(name=name, system_id=sysid, xbee_address=addr, rigid_body_id=rb,
                          radio=radio))
    return boats


__all__ = ["load_mission", "read_tasks", "read_graph", "read_team", "read_boats"]
