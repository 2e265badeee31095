"""Several coordinator radios: the ``radios`` list, which boat each carries, each radio's budget.

A mission talks to its fleet through one coordinator XBee (the ``radio``
section) or several (``radios``, a list). Each radio is its own 802.15.4
channel, its own serial port and baud, its own boats::

    radio:                       # what every radio shares
      pose_rate_hz: 20
      signing: true
    radios:
      - {port: /dev/serial/by-id/usb-FTDI_A-if00-port0, channel: 12}
      - {port: /dev/serial/by-id/usb-FTDI_B-if00-port0, channel: 15, baud: 57600,
         address: "0013A20040000002"}
    team:
      boats:
        - {name: boat1, system_id: 1, xbee_address: "...", rigid_body_id: 1, radio: 0}

With ``radios`` the ``radio`` section keeps the shared keys (``api_mode``,
``module``, ``pose_rate_hz``, ``heartbeat_hz``, ``signing``; ``baud`` as the
default of entries that give none) and may not name a ``port`` or a
``channel``: those are per radio. With one radio every boat is on radio 0;
with several every boat names its radio (no default: a boat on the wrong
channel is never heard).

``Mission.radios`` is a tuple of plain dicts, one per radio, each with every
key of ``RADIO_DEFAULTS`` plus ``index``; ``Mission.radio`` is radio 0's (so
the code that knows one radio reads what it always read). Each boat's radio
is ``Boat.radio``.

:func:`check_radio_budgets` runs the link budget (``drivers.mavlink.budget``)
of every radio of a ``radios`` list on its own boats at the mission's pose
rate, so that a radio loaded past its budget is an error at the line of its
entry, not a fleet that goes silent in the tank.
"""

from __future__ import annotations

import dataclasses

from . import fields as f
from .sections import RADIO_DEFAULTS, XBEE_BAUDS

CHANNELS = (0x0B, 0x1A)          # IEEE 802.15.4 2.4 GHz channels 11..26 (XBee CH)
RADIO_KEYS = ("port", "baud", "channel", "address")
SHARED_ONLY = ("port", "channel", "address")   # not in the radio section beside a radios list
BUDGET_SAMPLE_FRAMES = 64        # frames per stream for the load-time budget (the CLI uses 256)
XBEE_BROADCAST = 0xFFFF


def read_channel(node):
    lo, hi = CHANNELS
    return f.integer(node, lo, hi, what=f"an 802.15.4 channel ({lo}..{hi}, XBee CH 0x{lo:02X}..0x{hi:02X})")


def read_address(node):
    if node.kind == "scalar" and isinstance(node.value, int) and not isinstance(node.value, bool):
        raise node.error('must be quoted text of 16 hex digits, e.g. "0013A20040000001" '
                         "(unquoted digits are read as a number)")
    text = f.string(node, r"[0-9A-Fa-f]{16}", "16 hex digits (the coordinator XBee's SH+SL)")
    value = int(text, 16)
    if value == XBEE_BROADCAST:
        raise node.error(f"{text} is the XBee broadcast address, not a radio")
    return value


def _baud(node):
    baud = f.integer(node, what="an XBee baud rate")
    if baud not in XBEE_BAUDS:
        raise node.error(f"must be an XBee baud rate ({', '.join(map(str, XBEE_BAUDS))}), got {baud}")
    return baud


def read_radios(radio_node, radios_node, shared):
    """The radios as ``(tuple of dicts, tuple of entry nodes or None)``.

    ``shared``: the radio section as read (every key of RADIO_DEFAULTS). Without a
    ``radios`` list the one radio is ``shared`` itself."""
    if radios_node is None:
        return (dict(shared, index=0),), None
    if radio_node is not None and radio_node.kind == "map":
        for key in SHARED_ONLY:
            if key in radio_node.value:
                raise radio_node.value[key].error(
                    f"radio.{key} with a radios list: give each radio its own {key} in radios[k]",
                    at_key=True)
    items = f.sequence(radios_node, min_len=1, what="a list of radios {port, channel, baud, address}")
    out, seen = [], {"port": {}, "channel": {}, "address": {}}
    for k, item in enumerate(items):
        m = f.mapping(item, RADIO_KEYS, ("port", "channel"),
                      what="a radio {port, channel, baud, address}")
        r = dict(shared, index=k)
        r["port"] = f.string(m["port"], r"\S+", "a serial device path")
        r["channel"] = read_channel(m["channel"])
        if "baud" in m:
            r["baud"] = _baud(m["baud"])
        r["address"] = read_address(m["address"]) if "address" in m else None
        for key, why in (("port", "two radios cannot share one serial port"),
                         ("channel", "each radio needs its own 802.15.4 channel"),
                         ("address", "two radios cannot be one module")):
            value = r[key]
            if value is None:
                continue
            if value in seen[key]:
                shown = f"{value:016X}" if key == "address" else value
                raise m[key].error(f"{key} {shown} is also radios[{seen[key][value]}]'s: {why}")
            seen[key][value] = k
        out.append(r)
    return tuple(out), items


def assign_boats(boats, boat_nodes, radios, radio_items, team_node, n_robots):
    """Check each boat's ``radio`` against the radios; every radio of a list must carry a boat."""
    n = len(radios)
    if n > 1 and not boats:
        raise team_node.error(f"the mission lists {n} radios: give team.boats, each naming its radio "
                              f"(0..{n - 1}); a team given as N has no boat to assign")
    carried = {k: 0 for k in range(n)}
    for boat, node in zip(boats, boat_nodes):
        given = node.value.get("radio")
        if given is None:
            if n > 1:
                raise node.child_error("radio", f"missing: the mission lists {n} radios; say which "
                                                f"one carries {boat.name} (0..{n - 1})")
            continue
        if boat.radio >= n:
            which = "radios (0)" if radio_items is None else f"radios (0..{n - 1})"
            raise given.error(f"radio {boat.radio} is not in {which}"
                              + ("; the mission has one radio" if radio_items is None else ""))
        carried[boat.radio] += 1
    if radio_items is not None and n > 1:
        for k, c in carried.items():
            if not c:
                raise radio_items[k].error(f"no boat of team.boats names radio {k}: give it boats "
                                           "or remove it (an idle radio still has to answer)")
    for boat in boats:
        r = radios[boat.radio]
        if r.get("address") is not None and r["address"] == boat.xbee_address:
            raise radio_items[boat.radio].value["address"].error(
                f"{r['address']:016X} is also {boat.name}'s xbee_address")


def boats_of(mission, k):
    """The boats radio ``k`` carries (in team order)."""
    return tuple(b for b in mission.boats if getattr(b, "radio", 0) == k)


def radio_view(mission, k):
    """``mission`` as radio ``k`` sees it: its settings as ``radio``, its boats as the team
    (what the link budget and the radio bridge of one radio read)."""
    r = mission.radio_list[k]
    boats = boats_of(mission, k) if mission.boats else ()
    n = len(boats) if mission.boats else mission.n_robots
    radio = {key: r[key] for key in RADIO_DEFAULTS}
    return dataclasses.replace(mission, radio=radio, radios=(dict(r),), boats=boats, n_robots=n)


def radio_budgets(mission, sample_frames=256, **kw):
    """``[link_budget(radio k's view)]`` for every radio of the mission."""
    from drivers.mavlink.budget import link_budget

    return [link_budget(radio_view(mission, k), sample_frames=sample_frames, **kw)
            for k in range(len(mission.radio_list))]


def budget_problem(b, k):
    """One line saying why radio ``k``'s budget ``b`` does not fit (None: it fits)."""
    if b["fits"]:
        return None
    up, down = b["directions"]["uplink"]["load"], b["directions"]["downlink"]["load"]
    why = []
    if not b["uart_fits"]:
        which, load = ("uplink", up) if up >= down else ("downlink", down)
        why.append(f"{100 * load:.1f} % of {b['baud']} baud {which} (limit {100 * b['limit']:.0f} %)")
    if not b["air"]["fits"]:
        why.append(f"{100 * b['air']['time_per_s']:.1f} % air time of its channel "
                   f"(limit {100 * b['air']['limit']:.0f} %)")
    if b["frames_over_rf_limit"]:
        why.append("frames over the RF payload limit: " + ", ".join(b["frames_over_rf_limit"]))
    spread = ""
    if b["pose_messages_per_cycle"] > -(-b["n_boats"] // b["boats_per_pose_message"]):
        spread = (f" ({b['pose_messages_per_cycle']} pose relay messages a cycle: give a radio's "
                  f"boats consecutive system ids, {b['boats_per_pose_message']} share one message)")
    return (f"radio {k}: {b['n_boats']} boats at {b['pose_rate_hz']:g} Hz pose need "
            + " and ".join(why) + spread + f"; it carries at most {b['largest_fleet']} boats: "
            "move boats to another radio (or lower radio.pose_rate_hz)")


def check_radio_budgets(mission, radio_items):
    """Every radio of a ``radios`` list within its link budget, else an error at its entry."""
    if radio_items is None:
        return
    for k, b in enumerate(radio_budgets(mission, sample_frames=BUDGET_SAMPLE_FRAMES)):
        problem = budget_problem(b, k)
        if problem is not None:
            raise radio_items[k].error(problem)


__all__ = ["CHANNELS", "read_radios", "assign_boats", "boats_of", "radio_view", "radio_budgets",
           "budget_problem", "check_radio_budgets", "read_channel", "read_address"]
