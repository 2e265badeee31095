"""The optional ``mocap``, ``radio``, ``bus`` and ``daemon`` sections: validation and defaults.

Each reader returns a plain dict with every key present (defaults filled in).
"""

import ipaddress

from . import fields as f

MOCAP_DEFAULTS = {
    "server": "127.0.0.1",           # Motive (NatNet) host
    "transport": "multicast",        # multicast | unicast
    "multicast_group": "239.255.42.99",
    "command_port": 1510,
    "data_port": 1511,
    "rate_hz": 120.0,                # OptiTrack frame rate in the paper's tank
    "up_axis": "y",                  # Motive default is Y-up; the tank frame is z-up
    "pose_timeout_s": 1.0,
}

XBEE_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)
RADIO_MODULES = ("xbee-802.15.4", "xbee-zigbee")
RADIO_DEFAULTS = {
    "port": "/dev/ttyUSB0",
    "baud": 57600,
    "api_mode": 2,                   # 1, or 2 = escaped
    "module": "xbee-802.15.4",
    "pose_rate_hz": 20.0,
    "heartbeat_hz": 1.0,
    "signing": True,                 # MAVLink 2 signing on the link
    "channel": 0x0C,                 # 802.15.4 channel (XBee CH) of the coordinator and its boats
    "address": None,                 # the coordinator XBee's 64-bit address (SH+SL), if known
}

BUS_DEFAULTS = {
    "mode": "peer",
    "listen": ["tcp/127.0.0.1:7447"],
    "connect": [],
}

DAEMON_POLICIES = ("commanded", "arrivals")
DAEMON_DEFAULTS = {
    "policy": "commanded",           # X counts the commanded task (the paper's) or arrivals only
    "transit_aware": False,          # a boat in transit is not eligible to switch until it arrives
    "capture_margin_m": 0.25,        # at a task: within circle_radius_m + this of it
    "pose_stale_s": 0.1,             # no valid pose for longer: stale (in X, not eligible)
    "pose_lost_s": 1.0,              # no valid pose for longer: lost (out of the team)
    "ready_timeout_s": 10.0,         # the fleet must be ready within this, or the run stops
}

_HOST = r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?"


def _port(node):
    return f.integer(node, 1, 65535, what="a port number (integer 1..65535)")


def read_mocap(node):
    out = dict(MOCAP_DEFAULTS)
    if node is None:
        return out
    m = f.mapping(node, tuple(MOCAP_DEFAULTS))
    if "server" in m:
        out["server"] = f.string(m["server"], _HOST, "a host name or IPv4 address")
    if "transport" in m:
        out["transport"] = f.string(m["transport"], choices=("multicast", "unicast"))
    if "multicast_group" in m:
        text = f.string(m["multicast_group"])
        try:
            ok = ipaddress.IPv4Address(text).is_multicast
        except ValueError:
            ok = False
        if not ok:
            raise m["multicast_group"].error(f"must be an IPv4 multicast address (224.0.0.0/4), got {text!r}")
        out["multicast_group"] = text
    for key in ("command_port", "data_port"):
        if key in m:
            out[key] = _port(m[key])
    if out["command_port"] == out["data_port"]:
        bad = m.get("data_port") or m.get("command_port")
        raise bad.error(f"command_port and data_port must differ (both {out['data_port']})")
    if "rate_hz" in m:
        out["rate_hz"] = f.number(m["rate_hz"], 0, lo_open=True, unit="Hz")
    if "up_axis" in m:
        out["up_axis"] = f.string(m["up_axis"], choices=("y", "z"))
    if "pose_timeout_s" in m:
        out["pose_timeout_s"] = f.number(m["pose_timeout_s"], 0, lo_open=True, unit="s")
    return out


def read_radio(node):
    out = dict(RADIO_DEFAULTS)
    if node is None:
        return out
    m = f.mapping(node, tuple(RADIO_DEFAULTS))
    if "port" in m:
        out["port"] = f.string(m["port"], r"\S+", "a serial device path")
    if "baud" in m:
        baud = f.integer(m["baud"], what="an XBee baud rate")
        if baud not in XBEE_BAUDS:
            raise m["baud"].error(f"must be an XBee baud rate ({', '.join(map(str, XBEE_BAUDS))}), got {baud}")
        out["baud"] = baud
    if "api_mode" in m:
        mode = f.integer(m["api_mode"], what="1 or 2")
        if mode not in (1, 2):
            raise m["api_mode"].error(f"must be 1 or 2 (2 = escaped), got {mode}")
        out["api_mode"] = mode
    if "module" in m:
        out["module"] = f.string(m["module"], choices=RADIO_MODULES)
    for key in ("pose_rate_hz", "heartbeat_hz"):
        if key in m:
            out[key] = f.number(m[key], 0, lo_open=True, unit="Hz")
    if "signing" in m:
        out["signing"] = f.boolean(m["signing"])
    if "channel" in m or "address" in m:
        from .radios import read_address, read_channel

        if "channel" in m:
            out["channel"] = read_channel(m["channel"])
        if "address" in m:
            out["address"] = read_address(m["address"])
    return out


def _walk(node):
    yield node
    children = node.value.values() if node.kind == "map" else node.value if node.kind == "seq" else ()
    for child in children:
        yield from _walk(child)


def read_bus(node):
    """The bus section, validated by the bus package itself (``drivers.bus.config``),
    so the mission loader and the bus accept exactly the same sections."""
    out = {k: (list(v) if isinstance(v, list) else v) for k, v in BUS_DEFAULTS.items()}
    if node is None:
        return out
    m = f.mapping(node, tuple(BUS_DEFAULTS))
    out.update({k: v.plain() for k, v in m.items()})
    from drivers.bus.config import BusConfig
    from drivers.bus.errors import BusConfigError

    try:
        BusConfig.from_section(out, where=node.path)
    except BusConfigError as err:
        at = {n.path: n for n in _walk(node)}.get(err.field, node)
        raise at.error(err.problem, field=err.field) from None
    return out


__all__ = ["read_mocap", "read_radio", "read_bus", "MOCAP_DEFAULTS", "RADIO_DEFAULTS",
           "BUS_DEFAULTS", "XBEE_BAUDS", "RADIO_MODULES"]


def read_daemon(node):
    """The daemon's settings (``docs/missions.md``, ``daemon``); ``flotilla run`` flags override."""
    out = dict(DAEMON_DEFAULTS)
    if node is None:
        return out
    m = f.mapping(node, tuple(DAEMON_DEFAULTS))
    if "policy" in m:
        out["policy"] = f.string(m["policy"], choices=DAEMON_POLICIES)
    if "transit_aware" in m:
        out["transit_aware"] = f.boolean(m["transit_aware"])
    if "capture_margin_m" in m:
        out["capture_margin_m"] = f.number(m["capture_margin_m"], 0, lo_open=True, unit="m")
    for key in ("pose_stale_s", "pose_lost_s", "ready_timeout_s"):
        if key in m:
            out[key] = f.number(m[key], 0, lo_open=True, unit="s")
    if out["pose_stale_s"] > out["pose_lost_s"]:
        node_at = m["pose_stale_s"] if "pose_stale_s" in m else m["pose_lost_s"]
        raise node_at.error(f"pose_stale_s ({out['pose_stale_s']:g} s) must not exceed pose_lost_s "
                            f"({out['pose_lost_s']:g} s)")
    return out
