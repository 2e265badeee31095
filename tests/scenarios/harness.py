"""Play a behaviour scenario (JSON data) against a runner and check what came out.

The harness is the ground station and the world: it encodes the ground
station's frames with the reference implementations (pymavlink bindings of
the one dialect, drivers.mavlink.messages, drivers.xbee.frames), simulates
the boat's hull (the 3-DOF hull of hil_tests.hull, driven by the boat's
pulses through the ESC model of hil_tests.esc, 10 ms substeps),
relays the simulated pose, and decodes every byte the boat sends with
drivers.xbee and pymavlink.  Times in a scenario are seconds since the boat
booted.

Scenario keys (see tests/scenarios/*.json)::

    name, description
    duration_s, step_ms (default 50: one pose relay per step at 20 Hz)
    boat:   {system_id, start: [x_m, y_m, yaw_rad], wrap_in_ms (optional)}
    plant:  {hull: {field: value}}   hull of the simulation: hil_tests.hull_params.NOMINAL
            with fields scaled, like RANGES: multipliers of the nominal value,
            except motor_tau_s (seconds) and thrust_rev_n (fraction of
            thrust_fwd_n); added mass follows mass and inertia
    others: [{system_id, pose: [x, y, yaw]}]       other boats in the relay
    pose_hz (20), heartbeat_hz (1), pose_noise_m (0), seed (0), signing (false)
    streams: {"poses": [[on_s, off_s], ...], "heartbeat": [[on_s, off_s], ...]}
    events: [{at_s, send: go|estop|resume|hold|continue, ...args, corrupt?}
             | {at_s, raw_hex} | {at_s, raw_unsigned: {send: ...}, xbee_source: hex}
             | {at_s, clock_jump_ms: N} | {at_s, signing_link_id: N}]  (the
             station's frames from then on are a new signed stream, link id N,
             its timestamps going on: a station restarted on another link)  (the boat's tick counter jumps
             N ms < 2**29 before the step: a long silence, e.g. across
             the tick wrap, without simulating it)
             send: command takes {command: MAV_CMD number, param1}; any command
             takes override: {field: value} (set on the COMMAND_INT before
             packing), from_system: N (sent by another system id) and
             command_id: N (1..65535 in z; two events with one id are a
             command and its retry: two frames, two header seqs)
             corrupt: xbee_checksum | xbee_truncated | mavlink_crc | mavlink_incompat
             (an unknown incompatibility flag set, the CRC made good)
             split_reads: N: the boat reads this event's bytes in N steps
             (its UART is behind: the first part ends what it reads this
             step, the rest comes first in the following steps)
    expect: [{check: ..., ...}]  (see CHECKS; heartbeats may also check the last one's
             armed, guided (base_mode flags) and system_status: STANDBY, ACTIVE,
             CRITICAL, EMERGENCY)
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.generator.mavcrc import x25crc

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.xbee import frames as XF
from drivers.xbee.decoder import FrameDecoder
from hil_tests import hull_params
from hil_tests.esc import Esc, permille_to_pulse_us
from hil_tests.hull import Hulls

HERE = Path(__file__).resolve().parent
GCS64 = 0x0013A20040000001
BOAT64 = 0x0013A20040A1B2C1
STATES = {"idle": 0, "go": 1, "circle": 2, "failsafe": 3, "estop": 4}
FAILSAFES = {"pose_lost": 1, "gcs_lost": 2}


def load(name):
    path = HERE / (name if name.endswith(".json") else name + ".json")
    return json.loads(path.read_text())


def all_names():
    return sorted(p.stem for p in HERE.glob("*.json"))


@dataclass
class Sent:
    t: float
    event: dict
    seq: int | None      # MAVLink seq of the command frame (None: raw bytes)
    command: int | None
    command_id: int = 0  # the command id it carried (0: none)

    @property
    def ref(self):
        """What the boat echoes in COMMAND_ACK.result_param2: the id, else the seq."""
        return self.command_id or self.seq


@dataclass
class Trace:
    t: list = field(default_factory=list)          # step end times, s
    left: list = field(default_factory=list)
    right: list = field(default_factory=list)
    pose: list = field(default_factory=list)       # plant (x, y, yaw) at step end
    heartbeats: list = field(default_factory=list)  # (t, msg)
    statuses: list = field(default_factory=list)   # (t, msg)
    acks: list = field(default_factory=list)       # (t, msg)
    sent: list = field(default_factory=list)       # Sent, in event order
    bad_boat_frames: int = 0                       # boat output the references reject
    info: dict = field(default_factory=dict)

    def arrays(self):
        return (np.array(self.t), np.array(self.left), np.array(self.right),
                np.array(self.pose).reshape(-1, 3))


class GroundStation:
    """Encodes what the ground station sends; decodes what the boat sends."""

    def __init__(self, key=None):
        self.d = dialect()
        self.tx = self.d.MAVLink(None, srcSystem=P.GCS_SYSTEM_ID, srcComponent=P.GCS_COMPONENT_ID)
        self.rx = self.d.MAVLink(None, srcSystem=P.GCS_SYSTEM_ID, srcComponent=P.GCS_COMPONENT_ID)
        self.rx.robust_parsing = True
        if key:
            for m in (self.tx, self.rx):
                m.signing.secret_key = key
                m.signing.link_id = 1
            self.tx.signing.sign_outgoing = True
        self.plain = self.d.MAVLink(None, srcSystem=P.GCS_SYSTEM_ID, srcComponent=P.GCS_COMPONENT_ID)
        self.xbee = FrameDecoder(escaped=True)
        self.bad = 0
        self.address = GCS64     # the station's XBee: a scenario may swap it ("station_xbee")

    def frame_from(self, msg, system_id):
        """A frame signed like the station's but from another system id."""
        other = self.d.MAVLink(None, srcSystem=system_id, srcComponent=P.GCS_COMPONENT_ID)
        if self.tx.signing.secret_key:
            other.signing.secret_key = self.tx.signing.secret_key
            other.signing.sign_outgoing = True
            other.signing.link_id = 2
        seq = self.tx.seq
        other.seq = seq
        mav = msg.pack(other)
        self.tx.seq = (self.tx.seq + 1) % 256
        return XF.encode_frame(XF.rx64_packet(GCS64 + 1, mav), escaped=True), seq, mav

    def frame_unsigned(self, msg, src64=GCS64):
        """Like frame() but never signed (what an intruder or a misconfigured GCS
        sends), from XBee address src64."""
        seq = self.tx.seq
        self.plain.seq = seq
        mav = msg.pack(self.plain)
        self.tx.seq = (self.tx.seq + 1) % 256
        return XF.encode_frame(XF.rx64_packet(src64, mav), escaped=True), seq, mav

    def frame(self, msg):
        """(XBee API-2 bytes of an RX64 frame carrying msg, MAVLink seq used)."""
        seq = self.tx.seq
        mav = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return XF.encode_frame(XF.rx64_packet(self.address, mav), escaped=True), seq, mav

    def decode(self, data):
        """MAVLink messages in the boat's XBee output (frames to any address but
    the station's count as bad: e.g. telemetry redirected by a spoofed frame).

        The reference stream decoder keeps a frame that straddles two steps
        (at 57,600 baud a boat's frame often does), so nothing here assumes
        whole frames per step.
        """
        out = []
        for fr in self.xbee.feed(data):
            if not isinstance(fr, XF.Tx64Request) or fr.dest64 != self.address:
                self.bad += 1
                continue
            for m in self.rx.parse_buffer(fr.payload) or []:
                if m.get_type() == "BAD_DATA":
                    self.bad += 1
                else:
                    out.append(m)
        return out

    @property
    def bad_frames(self):
        """Boat output rejected by the references (XBee framing or MAVLink)."""
        return self.bad + self.xbee.stats.dropped()


def _in_windows(t, windows):
    return any(a <= t < b for a, b in windows)


def _command_msg(ev, sysid):
    target = ev.get("target", "self")
    target = sysid if target == "self" else (0 if target == "all" else int(target))
    kind = ev["send"]
    if kind == "go":
        msg = P.go_command(target, ev["task"], ev["x_m"], ev["y_m"], ev.get("radius_m", 0.25),
                           clockwise=ev.get("clockwise", False), speed_m_s=ev.get("speed_mps", 0.0))
    elif kind == "command":   # any COMMAND_INT: {"command": MAV_CMD number, "param1": ...}
        msg = P.hold_command(target)
        msg.command = int(ev["command"])
        msg.param1 = float(ev.get("param1", 0.0))
    else:
        msg = {"estop": P.estop_command, "resume": P.resume_command, "hold": P.hold_command,
               "continue": P.continue_command}[kind](target)
    if "command_id" in ev:
        msg.z = float(ev["command_id"])
    for name, value in ev.get("override", {}).items():   # e.g. {"frame": 1} or {"param3": 0.0}
        setattr(msg, name, value)
    return msg


def _corrupt(raw, how):
    """Damage a whole XBee frame (escaped bytes) in a named way."""
    data = bytearray(raw)
    if how == "xbee_checksum":
        body = bytearray(XF.unescape(bytes(data[1:])))
        body[-1] ^= 0x55
        return b"\x7e" + XF.escape(bytes(body))
    if how == "xbee_truncated":
        return bytes(data[:len(data) // 2])
    if how == "mavlink_crc":
        fd = bytearray(XF.decode_frame(bytes(data), escaped=True))
        fd[11 + 12] ^= 0xFF   # a payload byte of the MAVLink frame inside the RX64
        return XF.encode_frame(bytes(fd), escaped=True)
    if how == "mavlink_incompat":   # an incompatibility flag the boat does not know, CRC made good
        fd = bytearray(XF.decode_frame(bytes(data), escaped=True))
        mav = fd[11:]
        mav[2] |= 0x02
        plen = mav[1]
        extra = dialect().mavlink_map[mav[7] | mav[8] << 8 | mav[9] << 16].crc_extra
        crc = x25crc(bytes(mav[1:10 + plen]))
        crc.accumulate(bytes([extra]))
        mav[10 + plen:12 + plen] = crc.crc.to_bytes(2, "little")
        return XF.encode_frame(bytes(fd[:11] + mav), escaped=True)
    raise ValueError(f"corrupt: unknown kind {how!r}")


PLANT_SUBSTEP_MS = 10


def plant_hull(sc):
    """The HullParams of a scenario's plant (see the module docstring)."""
    over = dict(sc.get("plant", {}).get("hull", {}))
    base = hull_params.NOMINAL
    unknown = set(over) - set(hull_params.FIELDS)
    if unknown or set(sc.get("plant", {})) - {"hull"}:
        raise ValueError(f"plant: unknown keys {sorted(unknown or set(sc['plant']) - {'hull'})}")
    ch = {}
    for name, f in over.items():
        if name == "motor_tau_s":
            ch[name] = float(f)
        elif name == "thrust_rev_n":
            ch[name] = float(f) * base.thrust_fwd_n * over.get("thrust_fwd_n", 1.0)
        else:
            ch[name] = getattr(base, name) * float(f)
    if "thrust_fwd_n" in over and "thrust_rev_n" not in over:
        ch["thrust_rev_n"] = base.thrust_rev_n * float(over["thrust_fwd_n"])
    m = ch.get("mass_kg", base.mass_kg)
    iz = ch.get("inertia_z_kgm2", base.inertia_z_kgm2)
    ch.setdefault("x_udot_kg", -0.1 * m)
    ch.setdefault("y_vdot_kg", -1.5 * m)
    ch.setdefault("n_rdot_kgm2", -1.7 * iz)
    return base.with_(**ch).validate()


def _pulses(obs):
    """(left, right) pulse widths in us the boat drives (NaN: no pulse)."""
    pulse = getattr(obs, "pulse_us", None)
    if pulse is not None:
        return np.array([pulse], dtype=float)
    return permille_to_pulse_us(np.array([[obs.left, obs.right]]))


def run_scenario(sc, runner):
    """Play scenario ``sc`` (dict) on ``runner``; returns a Trace."""
    boat = sc["boat"]
    sysid = boat["system_id"]
    step_ms = int(sc.get("step_ms", 50))
    dt = step_ms / 1000.0
    steps = int(round(sc["duration_s"] * 1000 / step_ms))
    hull = Hulls(plant_hull(sc), 1)
    esc = Esc((1, 2))
    if step_ms % PLANT_SUBSTEP_MS:
        raise ValueError(f"step_ms {step_ms} is not a multiple of {PLANT_SUBSTEP_MS} ms")
    subs = step_ms // PLANT_SUBSTEP_MS
    sub_dt = PLANT_SUBSTEP_MS / 1000.0
    pose_period = 1.0 / sc.get("pose_hz", 20)
    hb_period = 1.0 / sc.get("heartbeat_hz", 1)
    streams = sc.get("streams", {})
    pose_on = streams.get("poses", [[0, 1e9]])
    hb_on = streams.get("heartbeat", [[0, 1e9]])
    noise = sc.get("pose_noise_m", 0.0)
    rng = np.random.default_rng(sc.get("seed", 0))
    key = bytes(range(32)) if sc.get("signing") else None
    gs = GroundStation(key)
    others = {o["system_id"]: tuple(o["pose"]) for o in sc.get("others", [])}
    events = sorted(enumerate(sc.get("events", [])), key=lambda ie: (ie[1]["at_s"], ie[0]))
    trace = Trace()
    trace.sent = [None] * len(events)
    trace.info = runner.start(sysid, key, boat.get("wrap_in_ms"))
    x, y, yaw = boat.get("start", [0.0, 0.0, 0.0])
    hull.place(0, x, y, yaw)
    pulses = np.array([[np.nan, np.nan]])   # nothing driven before the boat runs
    next_pose = 0.0
    next_hb = 0.0
    frame_no = 0
    ev_i = 0
    left = right = 0
    backlog = b""   # bytes the boat has not read yet (split_reads)
    split = None    # (start in rx, bytes of the frame left, reads left)
    for k in range(steps):
        t0 = k * dt
        t1 = t0 + dt
        rx = backlog
        backlog = b""
        # everything due in (t0, t1] is delivered before the boat runs at t1
        while next_pose <= t1 + 1e-9:
            if _in_windows(next_pose, pose_on):
                poses = dict(others)
                px, py = x, y
                if noise:
                    px += rng.normal(0, noise)
                    py += rng.normal(0, noise)
                poses[sysid] = (px, py, yaw)
                for msg in P.pose_relay_messages(poses, frame_no):
                    rx += gs.frame(msg)[0]
                frame_no += 1
            next_pose += pose_period
        while next_hb <= t1 + 1e-9:
            if _in_windows(next_hb, hb_on):
                rx += gs.frame(P.gcs_heartbeat())[0]
            next_hb += hb_period
        jump = 0
        while ev_i < len(events) and events[ev_i][1]["at_s"] <= t1 + 1e-9:
            idx, ev = events[ev_i]
            if "place" in ev:               # someone lifts the boat and sets it down elsewhere, at rest
                hull.place(0, *(float(v) for v in ev["place"]))
                x, y, yaw = (float(v) for v in hull.eta[0])
                trace.sent[idx] = Sent(t1, ev, None, None)
            elif "station_xbee" in ev:      # the station now sends from another XBee
                gs.address = int(ev["station_xbee"], 16)
                trace.sent[idx] = Sent(t1, ev, None, None)
            elif "signing_link_id" in ev:   # the station goes on as a new signed stream
                gs.tx.signing.link_id = int(ev["signing_link_id"])
                trace.sent[idx] = Sent(t1, ev, None, None)
            elif "clock_jump_ms" in ev:
                jump += int(ev["clock_jump_ms"])
                trace.sent[idx] = Sent(t1, ev, None, None)
            elif "raw_hex" in ev:
                rx += bytes.fromhex(ev["raw_hex"])
                trace.sent[idx] = Sent(t1, ev, None, None)
            elif "raw_unsigned" in ev:
                msg = _command_msg(ev["raw_unsigned"], sysid)
                raw, seq, _ = gs.frame_unsigned(msg, int(ev.get("xbee_source", hex(GCS64)), 16))
                rx += raw
                trace.sent[idx] = Sent(t1, ev, seq, msg.command)
            elif "from_system" in ev:    # a command from someone else than the station
                msg = _command_msg(ev, sysid)
                raw, seq, _ = gs.frame_from(msg, int(ev["from_system"]))
                rx += raw
                trace.sent[idx] = Sent(t1, ev, seq, msg.command)
            else:
                msg = _command_msg(ev, sysid)
                raw, seq, _ = gs.frame(msg)
                if ev.get("corrupt"):
                    raw = _corrupt(raw, ev["corrupt"])
                if ev.get("split_reads", 1) > 1:
                    split = (len(rx), len(raw), int(ev["split_reads"]))
                rx += raw
                trace.sent[idx] = Sent(t1, ev, seq, msg.command, P.command_id_of(msg))
            ev_i += 1
        if split is not None:
            start, length, reads = split
            take = -(-length // reads)
            backlog, rx = rx[start + take:], rx[:start + take]
            split = (0, length - take, reads - 1) if reads > 2 else None
        # hull moves under the pulses held during (t0, t1]
        for j in range(subs):
            hull.step(sub_dt, esc.command(pulses, t0 + j * sub_dt))
        x, y, yaw = (float(v) for v in hull.eta[0])
        if jump:
            runner.jump_ms(jump)
        obs = runner.step(step_ms, rx)
        left, right = obs.left, obs.right
        pulses = _pulses(obs)
        trace.t.append(t1)
        trace.left.append(left)
        trace.right.append(right)
        trace.pose.append((x, y, yaw))
        for m in gs.decode(obs.tx):
            name = m.get_type()
            if name == "HEARTBEAT":
                trace.heartbeats.append((t1, m))
            elif name == "FLOTILLA_BOAT_STATUS":
                trace.statuses.append((t1, m))
            elif name == "COMMAND_ACK":
                trace.acks.append((t1, m))
    trace.bad_boat_frames = gs.bad_frames
    return trace


# ----------------------------------------------------------------------------- checks

def _window(trace, a, b):
    t, l, r, pose = trace.arrays()
    sel = (t >= a - 1e-9) & (t <= b + 1e-9)
    if not sel.any():
        raise AssertionError(f"no steps in [{a}, {b}] s")
    return t[sel], l[sel], r[sel], pose[sel]


def _status_at(trace, at):
    for t, m in trace.statuses:
        if t >= at - 1e-9:
            return t, m
    raise AssertionError(f"no FLOTILLA_BOAT_STATUS at or after {at} s")


def check_motors_off(trace, c):
    t, l, r, _ = _window(trace, c["from_s"], c["to_s"])
    on = (l != 0) | (r != 0)
    assert not on.any(), f"motors not off at t={t[on][0]:.2f} s ({l[on][0]}, {r[on][0]})"


def check_motors_running(trace, c):
    t, l, r, _ = _window(trace, c["from_s"], c["to_s"])
    frac = float(((l != 0) | (r != 0)).mean())
    assert frac >= c.get("min_fraction", 0.95), f"thrust on only {frac:.0%} of [{c['from_s']}, {c['to_s']}] s"


def check_motors_off_within(trace, c):
    """Motors go off within within_s after after_s and stay off until until_s."""
    t, l, r, _ = _window(trace, c["after_s"], c["until_s"])
    off = (l == 0) & (r == 0)
    late = t > c["after_s"] + c["within_s"] + 1e-9
    bad = late & ~off
    assert not bad.any(), f"motors still on at t={t[bad][0]:.2f} s"
    if "not_before_s" in c:
        early = (t < c["not_before_s"]) & off
        assert not early.any(), f"motors off too early at t={t[early][0]:.2f} s"


def check_turns_toward(trace, c):
    """Heading error to the point shrinks to max_rad by at_s (the boat turned to it)."""
    px, py = c["point"]
    t, _, _, pose = _window(trace, c["from_s"], c["at_s"])
    def err(p):
        b = math.atan2(py - p[1], px - p[0])
        return abs(math.atan2(math.sin(b - p[2]), math.cos(b - p[2])))
    e0, e1 = err(pose[0]), err(pose[-1])
    assert e1 <= c["max_rad"], f"heading error {e1:.2f} rad at {t[-1]:.2f} s (was {e0:.2f})"
    if "min_initial_rad" in c:
        assert e0 >= c["min_initial_rad"], f"scenario starts already facing the point ({e0:.2f} rad)"


def check_approaches(trace, c):
    px, py = c["point"]
    _, _, _, pose = _window(trace, c["from_s"], c["to_s"])
    d0 = math.hypot(pose[0][0] - px, pose[0][1] - py)
    d1 = math.hypot(pose[-1][0] - px, pose[-1][1] - py)
    assert d1 <= d0 - c["min_gain_m"], f"distance to point {d0:.2f} -> {d1:.2f} m"


def check_radius(trace, c):
    cx, cy = c["center"]
    t, _, _, pose = _window(trace, c["from_s"], c["to_s"])
    rho = np.hypot(pose[:, 0] - cx, pose[:, 1] - cy)
    assert rho.min() >= c["min_m"] and rho.max() <= c["max_m"], \
        f"radius {rho.min():.3f}..{rho.max():.3f} m outside [{c['min_m']}, {c['max_m']}]"
    ang = np.unwrap(np.arctan2(pose[:, 1] - cy, pose[:, 0] - cx))
    turned = ang[-1] - ang[0]
    want = 1 if c.get("direction", "ccw") == "ccw" else -1
    assert turned * want >= c.get("min_turn_rad", math.pi), \
        f"went {turned:.2f} rad around the centre (wanted {c.get('direction', 'ccw')})"


def check_thrust_limits(trace, c):
    """Thrusts within +-max_permille, none inside the dead band (0 < |t| < min_nonzero);
    with saturates: some step in the window commands full thrust on one side."""
    t, l, r, _ = _window(trace, c.get("from_s", 0.0), c.get("to_s", 1e9))
    both = np.concatenate([l, r])
    top = c.get("max_permille", 1000)
    assert np.abs(both).max() <= top, f"thrust {np.abs(both).max()} over {top}"
    lo = c["min_nonzero"]
    inside = (both != 0) & (np.abs(both) < lo)
    assert not inside.any(), f"thrust {both[inside][0]} inside the dead band (< {lo})"
    if c.get("saturates"):
        full = np.maximum(np.abs(l), np.abs(r)) == top
        assert full.any(), f"never saturated (largest thrust {np.abs(both).max()})"
        # yaw priority: while saturated the two sides differ (the turn is kept)
        assert (l[full] != r[full]).all(), "saturated without a turn"


def check_status(trace, c):
    t, m = _status_at(trace, c["at_s"])
    assert t <= c["at_s"] + c.get("within_s", 1.1), f"first status after {c['at_s']} s only at {t:.2f} s"
    if "state" in c:
        assert m.state == STATES[c["state"]], f"state {m.state} at {t:.2f} s, expected {c['state']}"
    if "failsafe" in c:
        want = sum(FAILSAFES[f] for f in c["failsafe"])
        assert m.failsafe == want, f"failsafe bits {m.failsafe} at {t:.2f} s, expected {want}"
    if "task" in c:
        assert m.task == c["task"], f"task {m.task} at {t:.2f} s, expected {c['task']}"
    if "last_command_of_event" in c:
        want = trace.sent[c["last_command_of_event"]].ref & 0xFF
        assert m.last_command_seq == want, f"last_command_seq {m.last_command_seq}, expected {want}"
    for name, lo in c.get("min", {}).items():
        assert getattr(m, name) >= lo, f"{name} = {getattr(m, name)} at {t:.2f} s, expected >= {lo}"
    for name, hi in c.get("max", {}).items():
        assert getattr(m, name) <= hi, f"{name} = {getattr(m, name)} at {t:.2f} s, expected <= {hi}"


def check_ack(trace, c):
    s = trace.sent[c["of_event"]]
    result = getattr(dialect(), "MAV_RESULT_" + c.get("result", "ACCEPTED"))
    for t, m in trace.acks:
        if m.result_param2 == s.ref and m.command == s.command and t >= s.t - 1e-9:
            assert t <= s.t + c.get("within_s", 0.1), f"ACK of event {c['of_event']} only at {t:.2f} s"
            assert m.result == result, f"ACK result {m.result}, expected {c.get('result', 'ACCEPTED')}"
            assert (m.target_system, m.target_component) == (P.GCS_SYSTEM_ID, P.GCS_COMPONENT_ID)
            return
    raise AssertionError(f"no COMMAND_ACK for event {c['of_event']} (seq {s.seq}, id {s.command_id})")


def check_no_ack(trace, c):
    s = trace.sent[c["of_event"]]
    for t, m in trace.acks:
        if m.result_param2 == s.ref and m.command == s.command and t >= s.t - 1e-9:
            raise AssertionError(f"event {c['of_event']} (damaged) was acknowledged at {t:.2f} s")


def check_heartbeats(trace, c):
    a, b = c["from_s"], c["to_s"]
    times = [t for t, m in trace.heartbeats if a <= t <= b]
    n = len(times)
    want = (b - a) * c.get("rate_hz", 1.0)
    assert abs(n - want) <= 1, f"{n} heartbeats in [{a}, {b}] s, expected about {want:.0f}"
    for t, m in trace.heartbeats:
        assert m.type == dialect().MAV_TYPE_SURFACE_BOAT, f"heartbeat type {m.type}"
    last = [m for t, m in trace.heartbeats if a <= t <= b][-1]
    if "state" in c:
        state, _task, _fs = P.decode_custom_mode(last.custom_mode)
        assert state == STATES[c["state"]], f"heartbeat state {state}, expected {c['state']}"
    # the last heartbeat's MAVLink mode flags and system status (what a GCS shows)
    d = dialect()
    for key, flag in (("armed", d.MAV_MODE_FLAG_SAFETY_ARMED), ("guided", d.MAV_MODE_FLAG_GUIDED_ENABLED)):
        if key in c:
            assert bool(last.base_mode & flag) == c[key], f"heartbeat base_mode {last.base_mode:#x}: {key} is not {c[key]}"
    if "system_status" in c:
        want = getattr(d, "MAV_STATE_" + c["system_status"])
        assert last.system_status == want, f"heartbeat system_status {last.system_status}, expected {c['system_status']}"


def check_silent(trace, c):
    """The boat sends nothing in [from_s, to_s] (it has not heard the station)."""
    for kind in (trace.heartbeats, trace.statuses, trace.acks):
        for t, m in kind:
            assert not c["from_s"] <= t <= c["to_s"], f"boat sent {m.get_type()} at {t:.2f} s"


def check_speed_over_ground(trace, c):
    """The hull's mean speed over ground (from its poses) in [from_s, to_s] is in [min_mps, max_mps]."""
    t, _, _, pose = _window(trace, c["from_s"], c["to_s"])
    v = float(np.hypot(np.diff(pose[:, 0]), np.diff(pose[:, 1])).sum() / (t[-1] - t[0]))
    assert c["min_mps"] <= v <= c["max_mps"], \
        f"speed over ground {v:.3f} m/s outside [{c['min_mps']}, {c['max_mps']}]"


def check_yaw_rate(trace, c):
    """The hull's yaw rate (its poses' heading differenced step by step) stays
    within max_rad_s in [from_s, to_s]."""
    t, _, _, pose = _window(trace, c["from_s"], c["to_s"])
    rate = np.abs(np.diff(np.unwrap(pose[:, 2])) / np.diff(t))
    k = int(np.argmax(rate))
    assert rate[k] <= c["max_rad_s"], \
        f"yaw rate {rate[k]:.2f} rad/s at {t[k + 1]:.2f} s, over {c['max_rad_s']} rad/s"


CHECKS = {
    "yaw_rate": check_yaw_rate,
    "speed_over_ground": check_speed_over_ground,
    "silent": check_silent,
    "motors_off": check_motors_off,
    "motors_running": check_motors_running,
    "motors_off_within": check_motors_off_within,
    "turns_toward": check_turns_toward,
    "approaches": check_approaches,
    "radius": check_radius,
    "status": check_status,
    "thrust_limits": check_thrust_limits,
    "ack": check_ack,
    "no_ack": check_no_ack,
    "heartbeats": check_heartbeats,
}


def check(sc, trace):
    """Evaluate every expectation; returns a list of failure lines (empty: all hold)."""
    failures = []
    if trace.bad_boat_frames:
        failures.append(f"{trace.bad_boat_frames} boat frames rejected by drivers.xbee/pymavlink")
    for i, c in enumerate(sc.get("expect", [])):
        try:
            CHECKS[c["check"]](trace, c)
        except AssertionError as err:
            failures.append(f"expect[{i}] {c['check']}: {err}")
    return failures
