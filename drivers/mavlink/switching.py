"""Onboard switching on the wire: the station's setup and counts broadcasts, the boat's switch report.

Under ``switching: onboard`` (docs/protocol.md, "Onboard switching") the
ground station does not draw switches. It broadcasts

* the configuration, repeated every few seconds: one FLOTILLA_SWITCH_TASKS
  (task centres in mm, circle radius with MAVLink's sign rule, the seed of
  the boats' generators) and ``ceil(E / 4)`` FLOTILLA_SWITCH_EDGES (per edge
  ``{i, j}``: ``K[j, i]``, ``K[i, j]`` in 1/s and beta in 1/(s*robot), float32);
* the live counts X in FLOTILLA_COUNTS, at once on every change (``epoch``
  + 1) and repeated at a rate;

and each boat reports each of its own switches in FLOTILLA_SWITCH. Every
message of one configuration carries the same ``config`` id (1..255), so a
boat never mixes the counts of one configuration with the gains of another.
"""

import hashlib
import math
import struct

from . import dialect
from .messages import POSITION_LIMIT_MM, ProtocolError

MAX_TASKS = 8                 # x/y/count slots (array lengths in flotilla.xml)
MAX_EDGES = 8                 # edges a boat keeps (the firmware's table: 8 x 14 B of SRAM)
EDGES_PER_MESSAGE = 4         # FLOTILLA_SWITCH_EDGES slots
COUNTS_TIMEOUT_MS = 2000      # a boat stops switching when no counts came this long
SWITCH_REPORT_REPEATS = 2     # a switch report is sent again with this many telemetry cycles
FLAG_ENABLED = 1              # FLOTILLA_COUNTS_FLAGS_ENABLED
FLAG_SETTLED_ONLY = 2         # FLOTILLA_COUNTS_FLAGS_SETTLED_ONLY
EPOCH_MOD = 65536


def _f32(v):
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


def _mm(name, metres):
    v = int(round(float(metres) * 1000.0))
    if not math.isfinite(float(metres)) or not -POSITION_LIMIT_MM <= v <= POSITION_LIMIT_MM:
        raise ProtocolError(f"{name}: {metres} m is outside +-32.767 m (onboard switching sends mm)")
    return v


def edge_table(K, beta, edges):
    """``[(i, j, K[j, i], K[i, j], beta_ij), ...]`` per undirected edge, gains as float32 (what boats get)."""
    out = []
    for i, j in edges:
        i, j = int(i), int(j)
        out.append((i, j, _f32(K[j][i]), _f32(K[i][j]), _f32(beta[i][j])))
    return out


def check_size(n_tasks, n_edges):
    """None, or why a mission is too large for the boats' switching tables (one line)."""
    if n_tasks > MAX_TASKS:
        return f"{n_tasks} tasks, the boats' switching table holds {MAX_TASKS}"
    if n_edges > MAX_EDGES:
        return f"{n_edges} edges, the boats' switching table holds {MAX_EDGES}"
    return None


def config_id(positions_m, radius_m, seed, table):
    """1..255 from a hash of everything the configuration says (a change gives a new id, mostly)."""
    h = hashlib.sha256(repr((list(positions_m), float(radius_m), int(seed), table)).encode()).digest()
    return h[0] % 255 + 1


def setup_messages(positions_m, radius_m, clockwise, seed, table, config):
    """FLOTILLA_SWITCH_TASKS then the FLOTILLA_SWITCH_EDGES of one configuration.

    ``positions_m``: task centres ``[(x, y), ...]`` (tank frame, m); ``radius_m``
    the circle radius (> 0 m); ``seed`` 0..2**32-1; ``table`` from :func:`edge_table`.
    """
    d = dialect()
    n, e = len(positions_m), len(table)
    why = check_size(n, e)
    if why:
        raise ProtocolError(f"onboard switching: {why}")
    if not 1 <= int(config) <= 255:
        raise ProtocolError(f"config: {config} not in 1..255")
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ProtocolError(f"radius_m: {radius_m} must be finite and > 0")
    xs = [_mm(f"task {k} x", p[0]) for k, p in enumerate(positions_m)] + [0] * (MAX_TASKS - n)
    ys = [_mm(f"task {k} y", p[1]) for k, p in enumerate(positions_m)] + [0] * (MAX_TASKS - n)
    r = float(radius_m) if clockwise else -float(radius_m)
    out = [d.MAVLink_flotilla_switch_tasks_message(int(seed) & 0xFFFFFFFF, r, xs, ys, n, e, int(config))]
    for base in range(0, e, EDGES_PER_MESSAGE):
        part = table[base:base + EDGES_PER_MESSAGE]
        pad = EDGES_PER_MESSAGE - len(part)
        out.append(d.MAVLink_flotilla_switch_edges_message(
            [t[2] for t in part] + [0.0] * pad, [t[3] for t in part] + [0.0] * pad,
            [t[4] for t in part] + [0.0] * pad, [t[0] for t in part] + [0] * pad,
            [t[1] for t in part] + [0] * pad, base, e, int(config)))
    return out


def counts_message(epoch, counts, config, enabled=True, settled_only=False):
    """FLOTILLA_COUNTS: ``counts`` X per task (0..255 each), ``epoch`` mod 65536."""
    x = [int(c) for c in counts]
    if len(x) > MAX_TASKS or any(not 0 <= c <= 255 for c in x):
        raise ProtocolError(f"counts: {x} must be at most {MAX_TASKS} values in 0..255")
    flags = (FLAG_ENABLED if enabled else 0) | (FLAG_SETTLED_ONLY if settled_only else 0)
    return dialect().MAVLink_flotilla_counts_message(int(epoch) % EPOCH_MOD, x + [0] * (MAX_TASKS - len(x)),
                                                     int(config), flags)


def switch_message(time_boot_ms, switches, epoch, src, dst):
    """FLOTILLA_SWITCH (a boat's report; the boats build it themselves, this is for tests)."""
    return dialect().MAVLink_flotilla_switch_message(int(time_boot_ms) & 0xFFFFFFFF, int(switches) & 0xFFFF,
                                                     int(epoch) & 0xFFFF, int(src), int(dst))
