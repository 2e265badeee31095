"""Link budget of a mission's radio link, counted from really encoded frames.

Every stream is sampled: representative messages are built with the mission's
values (tasks, boats, radius; random poses inside the task area from a
seeded generator), encoded by :class:`~drivers.mavlink.link.MavlinkEndpoint`
(MAVLink 2, trailing-zero truncation, 13-byte signature when
``radio.signing``) and wrapped by ``drivers.xbee.frames`` in the module's API
frame (802.15.4: TX64 0x00 / RX64 0x80 / TX status 0x89; Zigbee: TX 0x10 /
RX 0x90 / TX status 0x8B), escaped for API mode 2. A stream's bytes per frame
is the mean length of its sample, so the expected escaping overhead comes
from the actual bytes (the signature and CRC make escapes vary frame to
frame); the worst case (every byte after 0x7E escaped) is reported too.

UART: 8N1, 10 bits per byte. The XBee serial link is full duplex, so each
direction is its own budget against the baud rate:

- uplink, the ground station's UART TX (and, broadcast, every boat's UART RX):
  pose relay, ground-station HEARTBEAT, commands;
- downlink, the ground station's UART RX: boats' HEARTBEAT and
  FLOTILLA_BOAT_STATUS, COMMAND_ACKs, and the module's TX status for every
  unicast command (broadcasts use frame id 0: no status).

The load is the larger direction's fraction of the baud rate. Each boat's own
UART is budgeted too (``boat_line``): its RX carries the broadcasts and its
share of the commands as RX64/0x90 frames, its TX its telemetry as TX
requests with frame id 0 (the boats ask for no TX status).

The air (``drivers.xbee.airtime``): every RF stream also occupies the one
shared 802.15.4 channel at 250 kbit/s. Per frame: PHY header 6 bytes, MAC
header and FCS (64-bit addresses, PAN id compression; broadcasts to 0xFFFF),
the MAVLink bytes; a unicast adds its 11-byte MAC ACK. ``air_busy`` is the
time with energy on the channel (what the HIL measures as occupancy);
``air_time`` adds what each exchange holds the channel for besides: the mean
first CSMA backoff (XBee RN, default 0), CCA, the turnarounds, at zero loss
(no retries). The air fits when ``air_time`` stays under ``AIR_LIMIT`` of
each second: unslotted CSMA-CA's collisions grow steeply beyond about half
of the channel time (Digi's RN = 0 makes every first CCA simultaneous), so
50 % is the ceiling, like the 70 % UART ceiling with its margin.

Commands: the
switch rate is bounded by ``N * max_i(-K[i, i])`` (every robot at the task with
the largest outflow), which holds while no beta reverses both directions of an
edge; each switch is one COMMAND_INT, one COMMAND_ACK and one TX status.
"""

import hashlib

import numpy as np

from drivers.xbee import airtime as air
from drivers.xbee import frames as xf
from drivers.xbee.link import RF_PAYLOAD_LIMIT, rx_frame_data, tx_frame_data, tx_status_frame_data
from drivers.errors import FlotillaError, MissionError

from . import messages as M
from . import switching as SW
from .link import MavlinkEndpoint

UART_BITS_PER_BYTE = 10
LOAD_LIMIT = 0.70
AIR_LIMIT = 0.50
SAMPLE_FRAMES = 256
_FIXED_UNIX_S = 1.8e9            # a fixed clock: the budget is reproducible
_KEY = hashlib.sha256(b"flotilla link budget sample key").digest()
_DIGI_OUI = 0x0013A200_00000000


class BudgetError(FlotillaError):
    """The mission's radio section cannot be budgeted (unknown module, bad rate)."""


def _boat_addresses(mission, n_boats=None):
    """``[(system_id, xbee64)]``; a team given as N (or ``n_boats``) gets ids 1..N and Digi-style addresses."""
    if mission.boats:
        return [(b.system_id, b.xbee_address) for b in mission.boats]
    if n_boats is not None:
        return [(i, _DIGI_OUI | 0x40A1B200 | i) for i in range(1, int(n_boats) + 1)]
    if mission.n_robots > 254:
        raise MissionError(mission.source, 0, "team.N",
                           f"{mission.n_robots} boats cannot share one radio fleet: MAVLink system "
                           "ids are 1..254 (split the fleet, or budget part of it with --boats K)")
    return [(i, _DIGI_OUI | 0x40A1B200 | i) for i in range(1, mission.n_robots + 1)]


def _area(mission):
    pos = np.array([t.position_m for t in mission.tasks], dtype=float).reshape(-1, 2)
    margin = 0.5 + float(mission.circle_radius_m)
    return pos.min(axis=0) - margin, pos.max(axis=0) + margin


class _Framer:
    """XBee API framing of the mission's module and API mode."""

    def __init__(self, module, api_mode):
        if module not in RF_PAYLOAD_LIMIT:
            raise BudgetError(f"radio.module: {module!r} is not one of {sorted(RF_PAYLOAD_LIMIT)}")
        if api_mode not in (1, 2):
            raise BudgetError(f"radio.api_mode: {api_mode!r} must be 1 or 2")
        self.module = module
        self.escaped = api_mode == 2

    def tx(self, frame_id, dest64, payload):
        return xf.encode_frame(tx_frame_data(self.module, frame_id, dest64, payload), self.escaped)

    def rx(self, src64, payload, rssi_dbm):
        return xf.encode_frame(rx_frame_data(self.module, src64, payload, rssi_dbm), self.escaped)

    def tx_status(self, frame_id):
        return xf.encode_frame(tx_status_frame_data(self.module, frame_id, True, False), self.escaped)


class _Sampler:
    """Builds the representative encoded frames of each stream."""

    def __init__(self, mission, signing, framer, rng, n_boats=None):
        key = _KEY if signing else None
        clock = lambda: _FIXED_UNIX_S  # noqa: E731  (timestamps still advance per frame)
        self.gcs = MavlinkEndpoint(M.GCS_SYSTEM_ID, M.GCS_COMPONENT_ID, key, clock=clock)
        self.boats = _boat_addresses(mission, n_boats)
        self.boat_ep = {s: MavlinkEndpoint(s, M.BOAT_COMPONENT_ID, key, clock=clock) for s, _ in self.boats}
        self.mission = mission
        self.framer = framer
        self.rng = rng
        self.lo, self.hi = _area(mission)

    def _pick_boat(self):
        return self.boats[int(self.rng.integers(len(self.boats)))]

    def pose_relay(self, n):
        out, mav = [], []
        ids = [s for s, _ in self.boats]
        k = 0
        while len(out) < n:
            poses = {s: (float(self.rng.uniform(self.lo[0], self.hi[0])),
                         float(self.rng.uniform(self.lo[1], self.hi[1])),
                         float(self.rng.uniform(-np.pi, np.pi))) for s in ids}
            for msg in M.pose_relay_messages(poses, 1000 + 6 * k):
                b = self.gcs.encode(msg)
                mav.append(b)
                out.append(self.framer.tx(0, xf.BROADCAST64, b))
            k += 1
        return out[:n], mav[:n]

    def gcs_heartbeat(self, n):
        mav = [self.gcs.encode(M.gcs_heartbeat()) for _ in range(n)]
        return [self.framer.tx(0, xf.BROADCAST64, b) for b in mav], mav

    def command(self, n):
        out, mav = [], []
        tasks = self.mission.tasks
        for i in range(n):
            sysid, addr = self._pick_boat()
            t = int(self.rng.integers(len(tasks)))
            x, y = tasks[t].position_m
            b = self.gcs.encode(M.go_command(sysid, t, x, y, self.mission.circle_radius_m))
            mav.append(b)
            out.append(self.framer.tx(1 + i % 255, addr, b))
        return out, mav

    def tx_status(self, n):
        return [self.framer.tx_status(1 + i % 255) for i in range(n)], [b""] * n

    def _from_boat(self, build, n):
        out, mav = [], []
        for _ in range(n):
            sysid, addr = self._pick_boat()
            b = self.boat_ep[sysid].encode(build())
            mav.append(b)
            out.append(self.framer.rx(addr, b, -int(self.rng.integers(30, 90))))
        return out, mav

    def _state_task(self):
        return int(self.rng.integers(0, 3)), int(self.rng.integers(len(self.mission.tasks)))

    def boat_heartbeat(self, n):
        return self._from_boat(lambda: M.boat_heartbeat(*self._state_task()), n)

    def boat_status(self, n):
        def build():
            state, task = self._state_task()
            r = self.rng.integers
            return M.boat_status(int(r(0, 2**31)), state, task, int(r(256)), 0, int(r(0, 200)),
                                 int(r(0, 50)), int(r(0, 20)), int(r(0, 5)),
                                 int(r(-1000, 1001)), int(r(-1000, 1001)))
        return self._from_boat(build, n)

    def command_ack(self, n):
        return self._from_boat(lambda: M.command_ack(16, 0, int(self.rng.integers(256))), n)

    # onboard switching (mission switching: onboard)
    def _switch_table(self):
        m = self.mission
        beta = m.beta if m.beta is not None else np.zeros_like(m.K)
        return SW.edge_table(m.K, beta, m.edges)

    def switch_setup(self, n):
        m = self.mission
        msgs = SW.setup_messages([t.position_m for t in m.tasks], m.circle_radius_m, False,
                                 int(self.rng.integers(1, 2**32)), self._switch_table(), 1)
        mav = [self.gcs.encode(msgs[i % len(msgs)]) for i in range(n)]
        return [self.framer.tx(0, xf.BROADCAST64, b) for b in mav], mav

    def switch_counts(self, n):
        m = self.mission
        mav = []
        for i in range(n):
            x = self.rng.multinomial(len(self.boats), np.full(m.n_tasks, 1.0 / m.n_tasks))
            mav.append(self.gcs.encode(SW.counts_message(i, np.minimum(x, 255), 1)))
        return [self.framer.tx(0, xf.BROADCAST64, b) for b in mav], mav

    def switch_report(self, n):
        t = self.mission.n_tasks
        return self._from_boat(lambda: SW.switch_message(
            int(self.rng.integers(0, 2**31)), int(self.rng.integers(1, 100)), int(self.rng.integers(65536)),
            int(self.rng.integers(t)), int(self.rng.integers(t))), n)


def _worst_length(frame, escaped):
    """Bytes of ``frame`` if every byte after the 0x7E had to be escaped (API mode 2).

    ``frame`` is already escaped: each escape pair holds one 0x7D marker (an
    escaped 0x7D data byte is 7D 5D), so its unescaped length is
    ``len - count(0x7D)``. API mode 1 never escapes: the length is the worst.
    """
    if not escaped:
        return len(frame)
    return 1 + 2 * (len(frame) - frame.count(xf.ESCAPE) - 1)


def _air(module, cast, mav_len, rn):
    """Per-frame channel figures of a stream (zeros for the module-local TX status)."""
    if cast == "local":
        return {"air_psdu_bytes": 0.0, "air_busy_us_per_frame": 0.0, "air_time_us_per_frame": 0.0}
    psdu = mav_len + air.mac_overhead(module, cast == "broadcast")
    ex = air.exchange_us(psdu, unicast=cast == "unicast", min_be=rn)
    return {"air_psdu_bytes": psdu, "air_busy_us_per_frame": ex["busy_us"],
            "air_time_us_per_frame": ex["time_us"]}


def _stream(name, direction, per_s, frames, mav, cast, escaped, module, rn):
    lengths = np.array([len(f) for f in frames], dtype=float)
    mav_len = np.array([len(b) for b in mav], dtype=float)
    mean = float(lengths.mean())
    worst = float(max(_worst_length(f, escaped) for f in frames)) if frames else 0.0
    on_air = _air(module, cast, float(mav_len.mean()), rn)
    return {**on_air,
        "air_busy_per_s": per_s * on_air["air_busy_us_per_frame"] * 1e-6,
        "air_time_per_s": per_s * on_air["air_time_us_per_frame"] * 1e-6,
        "name": name, "direction": direction, "cast": cast,
        "frames_per_s": float(per_s),
        "mavlink_bytes_per_frame": float(mav_len.mean()),
        "bytes_per_frame": mean,
        "bytes_per_frame_worst": worst,
        "bytes_per_s": per_s * mean,
        "sample": frames,
        "mavlink_sample": mav,
    }


def _radio(mission):
    r = dict(mission.radio)
    try:
        baud = int(r.get("baud", 57600))
        pose_hz = float(r.get("pose_rate_hz", 20))
        hb_hz = float(r.get("heartbeat_hz", 1))
    except (TypeError, ValueError) as err:
        raise BudgetError(f"radio: {err}") from None
    if baud <= 0 or pose_hz <= 0 or hb_hz <= 0:
        raise BudgetError("radio: baud, pose_rate_hz and heartbeat_hz must be > 0")
    return (baud, pose_hz, hb_hz, bool(r.get("signing", True)), str(r.get("module", "xbee-802.15.4")),
            int(r.get("api_mode", 2)))


def max_outflow(mission):
    """Largest per-robot leaving rate max_i(-K[i, i]) in 1/s."""
    return float(np.max(-np.diag(np.asarray(mission.K, dtype=float)))) if mission.n_tasks else 0.0


def _rates(n_boats, sysids, pose_hz, hb_hz, outflow, onboard=None):
    """Frames per second of each stream. ``onboard``: the mission's switching section when it
    says onboard (the station sends no switch commands; setup, counts and reports instead)."""
    windows = len(M.pose_windows(sysids))
    switches = n_boats * outflow
    cmd = 0.0 if onboard else switches
    out = {
        "pose_relay": pose_hz * windows, "gcs_heartbeat": hb_hz, "command": cmd,
        "boat_heartbeat": n_boats * hb_hz, "boat_status": n_boats * hb_hz,
        "command_ack": cmd, "tx_status": cmd,
    }
    if onboard:
        out["switch_setup"] = onboard["setup_frames"] / onboard["setup_period_s"]
        out["switch_counts"] = onboard["counts_rate_hz"] + switches   # repeats + one per change
        out["switch_report"] = (1 + SW.SWITCH_REPORT_REPEATS) * switches
    return out


_STREAMS = (  # name, direction, cast
    ("pose_relay", "uplink", "broadcast"),
    ("gcs_heartbeat", "uplink", "broadcast"),
    ("command", "uplink", "unicast"),
    ("boat_heartbeat", "downlink", "unicast"),
    ("boat_status", "downlink", "unicast"),
    ("command_ack", "downlink", "unicast"),
    ("tx_status", "downlink", "local"),
)
_ONBOARD_STREAMS = (
    ("switch_setup", "uplink", "broadcast"),
    ("switch_counts", "uplink", "broadcast"),
    ("switch_report", "downlink", "unicast"),
)


def _onboard(mission):
    """The switching section with the setup's frame count, or None under station switching."""
    sw = getattr(mission, "switching", None) or {}
    if sw.get("mode") != "onboard":
        return None
    return dict(sw, setup_frames=1 + -(-len(mission.edges) // SW.EDGES_PER_MESSAGE))


def _loads(streams, baud):
    out = {}
    for direction in ("uplink", "downlink"):
        bps = sum(s["bytes_per_s"] for s in streams if s["direction"] == direction)
        out[direction] = {"bytes_per_s": bps, "bits_per_s": bps * UART_BITS_PER_BYTE,
                          "load": bps * UART_BITS_PER_BYTE / baud}
    return out


def _air_totals(streams, limit):
    busy = sum(s["air_busy_per_s"] for s in streams)
    time_s = sum(s["air_time_per_s"] for s in streams)
    return {"busy_per_s": busy, "occupancy": busy, "time_per_s": time_s, "load": time_s,
            "limit": limit, "fits": time_s <= limit}


def _boat_line(streams, framer, n):
    """Bytes per second on one boat's UART (RX: broadcasts + 1/n of the commands)."""
    rx = tx = 0.0
    gs64 = _DIGI_OUI | 0x40A1B200
    for s in streams:
        if s["cast"] == "local":
            continue
        if s["direction"] == "uplink":
            share = 1.0 if s["cast"] == "broadcast" else 1.0 / n
            per = float(np.mean([len(framer.rx(gs64, b, -40)) for b in s["mavlink_sample"]]))
            rx += s["frames_per_s"] * share * per
        else:
            per = float(np.mean([len(framer.tx(0, gs64, b)) for b in s["mavlink_sample"]]))
            tx += s["frames_per_s"] / n * per
    return {"rx_bytes_per_s": rx, "tx_bytes_per_s": tx,
            "load": max(rx, tx) * UART_BITS_PER_BYTE / framer.baud}


def link_budget(mission, n_boats=None, limit=LOAD_LIMIT, seed=0, sample_frames=SAMPLE_FRAMES,
                air_limit=AIR_LIMIT, rn=air.XBEE_RN_DEFAULT):
    """The budget as a dict (see ``ground_station/commands/link_budget.py`` for the printout).

    ``n_boats`` evaluates another fleet size than the mission's (ids 1..n).
    """
    baud, pose_hz, hb_hz, signing, module, api_mode = _radio(mission)
    framer = _Framer(module, api_mode)
    framer.baud = baud
    rng = np.random.default_rng(seed)
    sampler = _Sampler(mission, signing, framer, rng, n_boats)
    if n_boats is None:
        sysids = [s for s, _ in sampler.boats]
        n = len(sysids)
    else:
        n = int(n_boats)
        sysids = list(range(1, n + 1))
    outflow = max_outflow(mission)
    onboard = _onboard(mission)
    kinds = _STREAMS + (_ONBOARD_STREAMS if onboard else ())
    rates = _rates(n, sysids, pose_hz, hb_hz, outflow, onboard)
    streams = []
    for name, direction, cast in kinds:
        frames, mav = getattr(sampler, name)(sample_frames)
        streams.append(_stream(name, direction, rates[name], frames, mav, cast, framer.escaped,
                               module, rn))
    loads = _loads(streams, baud)
    per_frame = {s["name"]: s["bytes_per_frame"] for s in streams}
    air_per_frame = {s["name"]: s["air_time_us_per_frame"] * 1e-6 for s in streams}

    def load_for(k):
        r = _rates(k, range(1, k + 1), pose_hz, hb_hz, outflow, onboard)
        up = sum(r[s] * per_frame[s] for s, d, _ in kinds if d == "uplink")
        down = sum(r[s] * per_frame[s] for s, d, _ in kinds if d == "downlink")
        return max(up, down) * UART_BITS_PER_BYTE / baud

    def air_for(k):
        r = _rates(k, range(1, k + 1), pose_hz, hb_hz, outflow, onboard)
        return sum(r[s] * air_per_frame[s] for s, _, _ in kinds)

    largest = 0
    for k in range(1, 255):
        if load_for(k) <= limit and air_for(k) <= air_limit:
            largest = k
        else:
            break
    air_totals = _air_totals(streams, air_limit)
    rf_limit = RF_PAYLOAD_LIMIT[module]
    too_big = [s["name"] for s in streams if s["cast"] != "local"
               and max(len(b) for b in s["mavlink_sample"]) > rf_limit[s["cast"]]]
    load = max(loads["uplink"]["load"], loads["downlink"]["load"])
    return {
        "mission": mission.name, "n_boats": n, "baud": baud, "module": module, "api_mode": api_mode,
        "signing": signing, "pose_rate_hz": pose_hz, "heartbeat_hz": hb_hz,
        "uart_bits_per_byte": UART_BITS_PER_BYTE,
        "pose_messages_per_cycle": len(M.pose_windows(sysids)), "boats_per_pose_message": M.POSE_SLOTS,
        "max_outflow_per_s": outflow, "commands_per_s": rates["command"],
        "switching": "onboard" if onboard else "station",
        "streams": streams, "directions": loads, "load": load, "limit": limit,
        "fits": load <= limit and not too_big and air_totals["fits"],
        "uart_fits": load <= limit,
        "air": air_totals, "rn": rn, "air_bit_rate": 250_000,
        "boat_line": _boat_line(streams, framer, n),
        "largest_fleet": largest, "largest_fleet_load": load_for(largest) if largest else None,
        "largest_fleet_air_load": air_for(largest) if largest else None,
        "rf_payload_limit": rf_limit, "frames_over_rf_limit": too_big,
        "escaping": "expected: mean over encoded sample frames" if api_mode == 2 else "none (API mode 1)",
        "sample_frames": sample_frames, "seed": seed,
    }


def budget_summary(budget):
    """The budget without the sample frames (JSON-friendly)."""
    out = dict(budget)
    out["streams"] = [{k: v for k, v in s.items() if k not in ("sample", "mavlink_sample")}
                      for s in budget["streams"]]
    return out
