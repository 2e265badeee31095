"""The Zenoh configuration of a Flotilla process, built from a mission's ``bus`` section.

Section (defaults shown)::

    bus:
      mode: peer                       # peer | client
      listen: ["tcp/127.0.0.1:7447"]   # endpoints this process accepts connections on
      connect: []                      # endpoints (peers or a zenohd router) to dial

What is always set, whatever the section says:

* multicast scouting off: nothing is announced on, or discovered from, the lab
  network; processes find each other only through ``listen``/``connect``;
* gossip scouting left at zenoh's default (on), so peers that all dial one
  peer (e.g. the ground station) learn each other's listen endpoints and
  connect directly;
* ``scouting/delay`` left at zenoh's default: ``open`` may wait up to 0.5 s
  for the connections to settle (seen with eclipse-zenoh 1.10 on loopback,
  in some opens only). Readiness is still checked explicitly (see session).
* the default listen endpoint is loopback only; listening elsewhere must be
  written in the mission.
* the transport lease is ``LEASE_MS`` (1 s, zenoh's default is 10 s) with
  ``KEEP_ALIVE`` (4) keep-alives per lease: a peer that stops talking (a
  frozen process, a pulled cable) has its link closed, and its liveliness
  tokens dropped, about 1 s later instead of 10 s. Both ends use the same
  value (every Flotilla process builds its config here); on a lossy Wi-Fi
  link 250 ms keep-alives are still few bytes.

``client`` mode is for a multi-host deployment around a ``zenohd`` router:
the process only dials ``connect`` (at least one endpoint) and does not
listen, so ``listen`` must be left at its default or empty.

Endpoints: ``tcp/HOST:PORT``, ``udp/HOST:PORT``, ``ws/HOST:PORT`` or
``unixsock-stream/PATH``, optionally followed by zenoh's ``?metadata`` and
``#config`` parts (e.g. ``tcp/192.168.1.10:7447#iface=eth0``); TLS and QUIC need key material this section cannot
carry and are refused.
"""

import json
import re
from dataclasses import dataclass

import zenoh

from drivers.errors import MissionError

from .errors import BusConfigError

DEFAULT_PORT = 7447
LEASE_MS = 1000           # transport/link/tx/lease: a silent link is closed after this
KEEP_ALIVE = 4            # transport/link/tx/keep_alive: keep-alives per lease period
DEFAULT_LISTEN = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)
MODES = ("peer", "client")
_HOSTPORT = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")
_PROTOCOLS = ("tcp", "udp", "ws", "unixsock-stream")


@dataclass(frozen=True)
class BusConfig:
    mode: str = "peer"
    listen: tuple = DEFAULT_LISTEN
    connect: tuple = ()

    @classmethod
    def from_section(cls, section, where="bus"):
        """Validate a ``bus`` mapping (None = all defaults); BusConfigError names the field."""
        if section is None:
            section = {}
        if not isinstance(section, dict):
            raise BusConfigError(where, f"must be a mapping, not {type(section).__name__}")
        unknown = sorted(set(section) - {"mode", "listen", "connect"})
        if unknown:
            raise BusConfigError(f"{where}.{unknown[0]}",
                                 "unknown field (expected mode, listen, connect)")
        mode = section.get("mode", "peer")
        if mode not in MODES:
            raise BusConfigError(f"{where}.mode", f"{mode!r} is not one of peer, client")
        listen = _endpoints(section.get("listen", list(DEFAULT_LISTEN)), f"{where}.listen")
        connect = _endpoints(section.get("connect", []), f"{where}.connect")
        if mode == "client":
            if listen not in ((), DEFAULT_LISTEN):
                raise BusConfigError(f"{where}.listen",
                                     "a client does not listen; leave it empty in client mode")
            listen = ()
            if not connect:
                raise BusConfigError(f"{where}.connect",
                                     "client mode needs at least one router endpoint to connect to")
        elif not listen and not connect:
            raise BusConfigError(where, "a peer that neither listens nor connects can reach nobody")
        cfg = cls(mode, listen, connect)
        cfg.to_zenoh(where)  # let zenoh parse it too, so bad endpoints fail here
        return cfg

    def with_endpoints(self, listen=None, connect=None):
        """A copy with ``listen``/``connect`` replaced (re-validated)."""
        return BusConfig.from_section({
            "mode": self.mode,
            "listen": list(self.listen if listen is None else listen),
            "connect": list(self.connect if connect is None else connect)})

    def to_zenoh(self, where="bus"):
        """A fresh ``zenoh.Config`` for this section."""
        conf = zenoh.Config()
        items = [
            ("mode", json.dumps(self.mode), f"{where}.mode"),
            ("listen/endpoints", json.dumps(list(self.listen)), f"{where}.listen"),
            ("connect/endpoints", json.dumps(list(self.connect)), f"{where}.connect"),
            ("scouting/multicast/enabled", "false", None),
            ("transport/link/tx/lease", str(LEASE_MS), None),
            ("transport/link/tx/keep_alive", str(KEEP_ALIVE), None),
        ]
        if self.listen:
            # A busy port must fail the open, not leave a session nobody can reach.
            items.append(("listen/exit_on_failure", "true", f"{where}.listen"))
        for key, value, field in items:
            try:
                conf.insert_json5(key, value)
            except zenoh.ZError as err:
                raise BusConfigError(field or where, zenoh_message(err)) from None
        return conf


def _endpoints(value, field):
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise BusConfigError(field, f"must be a list of endpoints, not {type(value).__name__}")
    out = []
    for i, ep in enumerate(value):
        f = f"{field}[{i}]"
        if not isinstance(ep, str):
            raise BusConfigError(f, f"{ep!r} is not an endpoint string")
        proto, sep, address = ep.partition("/")
        if not sep or not address:
            raise BusConfigError(f, f"{ep!r} is not PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447)")
        if proto not in _PROTOCOLS:
            raise BusConfigError(f, f"protocol {proto!r} not supported (use one of {', '.join(_PROTOCOLS)})")
        if proto != "unixsock-stream":
            m = _HOSTPORT.fullmatch(re.split(r"[?#]", address, maxsplit=1)[0])
            if not m or int(m["port"]) > 65535:
                raise BusConfigError(f, f"{ep!r}: address must be HOST:PORT with PORT 0..65535")
        if ep in out:
            raise BusConfigError(f, f"{ep!r} is listed twice")
        out.append(ep)
    return tuple(out)


def zenoh_message(err):
    """zenoh's error text without the Rust source locations (one line)."""
    text = str(err)
    text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", text)
    return " ".join(text.split()) or type(err).__name__


def bus_config_from_mission(mission):
    """The BusConfig of a loaded Mission; a bad section is a MissionError on its file."""
    try:
        return BusConfig.from_section(mission.bus)
    except BusConfigError as err:
        raise MissionError(mission.source, 0, err.field, err.problem) from None
