"""The ground station's radio bridge: poses out, heartbeats out, commands out, telemetry in.

One XBee module on a serial port (pyserial, or the HIL's lockstep
endpoint: this code does not know which), API frames from
``drivers.xbee.frames`` (escaped in API mode 2), MAVLink 2 through
``drivers.mavlink.link.MavlinkEndpoint`` (signed when ``radio.signing``):

* the motion-capture poses of every boat, relayed as FLOTILLA_POSE_RELAY
  broadcasts at ``radio.pose_rate_hz`` (only poses fresher than 0.1 s); with
  :attr:`RadioBridge.relay_on_frame` (the wall clock, where a pass runs when a
  frame arrives) the relay due goes out from the pass that takes the next
  frame, so it carries a frame taken a moment ago, not one up to a frame
  period old (at most ``relay_grace_s`` late: two frame periods);
* the GCS HEARTBEAT at ``radio.heartbeat_hz``;
* commands: :meth:`send` (a unicast with a frame id whose TX status is
  tracked, or a broadcast to system 0);
* every telemetry frame decoded and handed to :meth:`on_message`.

Readiness, one clear line per problem instead of a hang: the station's own
module must answer an AT command (a module in transparent mode, AP=0, does
not), and when its port comes back (:meth:`RadioBridge.port_reconnected`) it
is asked again, and its API mode, channel and PAN id compared with the
start's (:mod:`.module_check`): a module that came back otherwise makes
the bridge not ready, with one line saying what changed; every boat's rigid
body must be seen by the mocap; every boat must be heard from the address
the mission gives (a boat whose radio has a 16-bit
address MY != FFFE arrives as RX16 and is named; a wrong ``xbee_address``
gets TX status "no ACK").

Subclasses add what decides the commands (:class:`~ground_station.daemon.station.DaemonStation`,
the HIL's scripted station) through :meth:`tick`, :meth:`on_pose` and :meth:`on_message`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import repeat

from drivers.mavlink import messages as P
from drivers.mavlink.link import MavlinkEndpoint
from drivers.xbee import frames as XF
from drivers.xbee.decoder import FrameDecoder
from drivers.xbee.link import tx_frame_data
from ground_station.errors import FlotillaError

from .module_check import FRAME_IDS, ModuleCheck

SIGNING_EPOCH_S = 1.8e9          # lockstep signing clock: fixed Unix time + simulated time
POSE_FRESH_S = 0.1               # only poses newer than this are relayed
RELAY_GRACE_FRAMES = 2           # relay_on_frame: a due relay waits for a frame this many periods
RELAY_QUIET_S = 0.002            # relay_on_frame: work that can wait does, from this long before a due relay
MAX_PUT_OFF_S = 0.025            # ... for this long in a row at most (several radios' windows could tile a period)


class FleetNotReady(FlotillaError):
    """The fleet cannot start: one line per problem."""

    exit_status = 2


@dataclass
class BoatLink:
    name: str
    system_id: int
    address64: int
    rigid_body_id: int
    heard_at_s: float | None = None
    heard_from64: int | None = None
    last_status: dict | None = None
    last_heartbeat: dict | None = None
    no_ack_reports: int = 0


@dataclass
class StationStats:
    relays_sent: int = 0
    heartbeats_sent: int = 0
    commands_sent: int = 0
    command_retries: int = 0
    commands_acked: int = 0
    commands_failed: int = 0
    rx16_frames: int = 0
    unknown_sources: dict = field(default_factory=dict)
    # link statistics (the live status, ground_station/daemon/status.py)
    bytes_out: int = 0               # bytes written to the station's serial port
    bytes_in: int = 0                # bytes read from it
    tx_status_failed: int = 0        # TX status reports of a unicast that was not delivered
    frames_in: int = 0               # XBee API frames decoded (the recording's /daemon/link_stats)
    frames_out: int = 0              # XBee API frames written
    mocap_frames: int = 0            # motion-capture frames taken
    mocap_frames_lost: int = 0       # gaps in the mocap frame counter
    last_mocap_frame: int | None = None

    def mocap_frame(self, number):
        """Count a mocap frame; a jump in its number counts the frames skipped as lost."""
        last = self.last_mocap_frame
        if last is not None and number > last + 1:
            self.mocap_frames_lost += number - last - 1
        self.last_mocap_frame = number
        self.mocap_frames += 1


class RadioBridge:
    """See the module docstring. ``clock``: ``.monotonic()`` seconds and ``.now_us``."""

    def __init__(self, mission, serial, mocap, clock, record, key=None, ready_timeout_s=5.0,
                 module="xbee-802.15.4", boats=None, signing_clock=None, radio=None, link_id=0,
                 label="station radio"):
        """``signing_clock``: Unix seconds for MAVLink signing timestamps (a real
        station: ``time.time``, so they never go backwards across restarts); default
        a fixed epoch plus ``clock`` (the lockstep HIL: a run replays to the bit).
        ``radio``: this radio's settings (default the mission's ``radio``); ``link_id``: the
        MAVLink signing link id of its stream (the radio's index: each radio signs its own
        stream); ``label``: how readiness lines name it."""
        self.mission = mission
        self.ser = serial
        self.mocap = mocap
        self.clock = clock
        self.record = record
        self.module = module
        self.radio = radio = dict(mission.radio if radio is None else radio)
        self.label = label
        self.where = ""          # " on radio K (channel C)" in the boats' readiness lines, several radios
        self.escaped = radio["api_mode"] == 2
        self.pose_period_s = 1.0 / radio["pose_rate_hz"]
        self.hb_period_s = 1.0 / radio["heartbeat_hz"]
        if signing_clock is None:
            def signing_clock():
                return SIGNING_EPOCH_S + clock.monotonic()
        self.mav = MavlinkEndpoint(P.GCS_SYSTEM_ID, P.GCS_COMPONENT_ID, signing_key=key,
                                   link_id=link_id, clock=signing_clock)
        self.unix_clock = signing_clock
        self.lease = None        # optional: .frame() after each signed encode (resume.Lease)
        self.mav_tap = None      # optional: .tx(frame), .rx(source64, payload) (the .tlog writer)
        self.decoder = FrameDecoder(escaped=self.escaped)
        self.boats = {b.name: BoatLink(b.name, b.system_id, b.xbee_address, b.rigid_body_id)
                      for b in (boats if boats is not None else mission.boats)}
        self.by_sysid = {b.system_id: b for b in self.boats.values()}
        self.by_body = {b.rigid_body_id: b for b in self.boats.values()}
        self.tasks = {t.name: (i, t.position_m) for i, t in enumerate(mission.tasks)}
        self.poses = {}          # system id -> (x, y, yaw, t_s)
        self._columns_for = (None, None)   # (body ids, their system ids): _column_boats
        self.bodies_seen = set()
        self.mocap_frame = 0        # the newest mocap frame number taken (the relay's `frame`)
        self.next_pose_s = 0.0
        self.relay_on_frame = False      # True: a due relay waits for the pass taking a new frame
        self._frame_records = []         # relay_on_frame: (t_us, fields) recorded after the relay
        self.relay_grace_s = RELAY_GRACE_FRAMES / mission.mocap["rate_hz"]
        self.next_hb_s = 0.0
        self._frame_id = 0
        self._frame_boat = {}    # frame id of a unicast -> boat name
        self.ready_timeout_s = float(ready_timeout_s)
        self.at_answered = False
        self.at_sent_s = None
        # a radios list states each radio's channel (and maybe its address): check the module
        expect = None
        if getattr(mission, "radios", ()):
            expect = {"channel": radio.get("channel"), "address": radio.get("address"),
                      "where": f"radios[{radio.get('index', 0)}]"}
        self.module_check = ModuleCheck(radio["api_mode"], expect=expect, label=label)
        self.say = None              # optional: one line for the operator (the module check's)
        self.ready = False
        self.was_ready = False
        self.suppress = {"heartbeat": False, "poses": False}
        self.stats = StationStats()

    # --- wire ----------------------------------------------------------------
    def _write_frame(self, frame_data):
        data = XF.encode_frame(frame_data, self.escaped)
        self.ser.write(data)
        self.stats.bytes_out += len(data)
        self.stats.frames_out += 1

    def _next_frame_id(self):
        self._frame_id = self._frame_id % 255 + 1
        return self._frame_id

    def _broadcast(self, msg):
        self._broadcast_bytes(self.mav.encode(msg))

    def _broadcast_bytes(self, data):
        if self.lease is not None:
            self.lease.frame()       # its timestamp inside the reservation on disk
        self._write_frame(tx_frame_data(self.module, 0, XF.BROADCAST64, data))
        if self.mav_tap is not None:
            self.mav_tap.tx(data)        # after the write: the .tlog's file is not in its way

    def _unicast(self, boat, msg, frame_id):
        data = self.mav.encode(msg)
        if self.lease is not None:
            self.lease.frame()
        self._write_frame(tx_frame_data(self.module, frame_id, boat.address64, data))
        if self.mav_tap is not None:
            self.mav_tap.tx(data)

    def send(self, target_system, msg):
        """One new MAVLink frame: unicast to a boat (by system id) with a tracked frame
        id, or a broadcast for system 0. Returns the frame's MAVLink header seq."""
        seq = self.mav.next_seq
        if target_system == 0:
            self._broadcast(msg)
        else:
            boat = self.by_sysid[target_system]
            fid = self._next_frame_id()
            self._frame_boat[fid] = boat.name
            self._unicast(boat, msg, fid)
        return seq

    # --- loop ----------------------------------------------------------------
    def step(self):
        """One pass at the clock's current time: read, relay, heartbeat, then :meth:`tick`."""
        now = self.clock.monotonic()
        if self.at_sent_s is None:
            for cmd in self.module_check.first_queries():
                self._ask(cmd)
            self.at_sent_s = now
        on_frame = self.relay_on_frame
        if not on_frame:
            self._read_port(now)
        taken = self._mocap(now)
        due = now + 1e-9 >= self.next_pose_s
        if due and on_frame and not taken and now < self.next_pose_s + self.relay_grace_s:
            due = False          # the pass that takes the next frame relays it
        if due:
            self._relay(now)
            self.next_pose_s += self.pose_period_s
            if self.next_pose_s <= now:
                self.next_pose_s = now + self.pose_period_s
        if on_frame:
            # what need not precede the relay's write comes after it: the frames' records,
            # the port's bytes (telemetry), the module check
            self._record_frames()
            self._read_port(now)
        if now + 1e-9 >= self.next_hb_s:
            if not self.suppress["heartbeat"]:
                self._broadcast(P.gcs_heartbeat())
                self.stats.heartbeats_sent += 1
            self.next_hb_s += self.hb_period_s
        self.tick(now)
        if self.ready:
            self.was_ready = True
        elif not self.was_ready and now >= self.ready_timeout_s:
            self.check_ready(now)

    def _read_port(self, now):
        self._read(now)
        got = self.module_check.step(now, self._ask)
        if got is not None:
            self._module_event(*got)

    def _record_frames(self):
        """The ``/mocap/frame`` records of the frames this pass took (relay_on_frame: after
        the relay's write)."""
        for t_us, fields in self._frame_records:
            self.record.add("/mocap/frame", t_us, **fields)
        self._frame_records.clear()

    def relay_soon(self, now):
        """relay_on_frame: a pose relay is due within ``RELAY_QUIET_S`` seconds, or is due and
        waits for its frame. Work that can wait (a record chunk, a .tlog flush, the garbage
        collector) is put off until the relay is written, so the frame that carries it does not
        wait in the socket behind a millisecond of it (at most a frame period and the grace
        later: ``relay_grace_s``)."""
        return self.relay_on_frame and now + RELAY_QUIET_S >= self.next_pose_s

    def port_reconnected(self):
        """The serial port was reopened (a link's ``on_reconnect``): check the module again."""
        self.module_check.port_back()

    def _ask(self, cmd):
        self._write_frame(XF.at_command(FRAME_IDS[cmd], cmd))

    def _module_event(self, event, line, changed):
        self.record.add("/daemon/module", self.clock.now_us, event=event, line=line,
                        changed={k: list(v) for k, v in changed.items()},
                        settings=dict(self.module_check.reference))
        if self.module_check.problem is not None:
            self.ready = False
        if self.say is not None:
            self.say(line)

    def tick(self, now):
        """What decides and sends commands (subclasses)."""

    def on_pose(self, boat, pose, now):
        """A boat's pose from a mocap frame (valid or not)."""

    def on_message(self, boat, name, msg, fields, now):
        """A MAVLink message from a boat (subclasses)."""

    def _mocap(self, now):
        """Take every frame waiting; returns how many."""
        taken = 0
        while True:
            frame = self.mocap.poll(0.0)
            if frame is None:
                return taken
            taken += 1
            self.stats.mocap_frame(frame.frame_number)
            # one record a frame, columns per boat: a pose each would be 6,000
            # records a second for 50 boats at 120 Hz
            by_body, seen, poses = self.by_body, self.bodies_seen, self.poses
            # (the hook is skipped where no subclass fills it: 6,000 calls a second at 50 boats)
            on_pose = None if type(self).on_pose is RadioBridge.on_pose else self.on_pose
            cols = getattr(frame, "columns", None)      # a ColumnFrame: every body tracked
            if cols is not None and on_pose is None:
                sids = self._column_boats(cols[0])
                if sids:                 # every body is a boat's: the columns are the record's
                    _ids, xs, ys, yaws = cols
                    seen.update(_ids)
                    poses.update(zip(sids, zip(xs, ys, yaws, repeat(now))))
                    self.mocap_frame = frame.frame_number
                    self._frame_record({"frame": frame.frame_number, "stamp_s": frame.timestamp_s,
                                        "boat": list(sids), "x_m": xs, "y_m": ys, "yaw_rad": yaws,
                                        "valid": [True] * len(sids)})
                    continue
            ids, xs, ys, yaws, valids = [], [], [], [], []
            for body_id, pose in frame.poses.items():
                boat = by_body.get(body_id)
                if boat is None:
                    continue
                x, y, yaw, valid = pose.x_m, pose.y_m, pose.yaw_rad, pose.valid
                sid = boat.system_id
                ids.append(sid)
                xs.append(x)
                ys.append(y)
                yaws.append(yaw)
                valids.append(valid)
                if on_pose is not None:
                    on_pose(boat, pose, now)
                if not valid:
                    continue
                seen.add(body_id)
                poses[sid] = (x, y, yaw, now)
            self.mocap_frame = frame.frame_number
            if not ids:
                continue
            self._frame_record({"frame": frame.frame_number, "stamp_s": frame.timestamp_s,
                                "boat": ids, "x_m": xs, "y_m": ys, "yaw_rad": yaws, "valid": valids})

    def _frame_record(self, fields):
        """A frame's ``/mocap/frame`` record: now, or (relay_on_frame) after the relay."""
        if self.relay_on_frame:
            self._frame_records.append((self.clock.now_us, fields))
        else:
            self.record.add("/mocap/frame", self.clock.now_us, **fields)

    def _column_boats(self, body_ids):
        """The system ids of a ColumnFrame's bodies in its order, or None when one is no
        boat's (kept for the last tuple of ids asked: the mocap's, every frame)."""
        if self._columns_for[0] is not body_ids:
            by_body = self.by_body
            sids = (tuple(by_body[b].system_id for b in body_ids)
                    if all(b in by_body for b in body_ids) else None)
            self._columns_for = (body_ids, sids)
        return self._columns_for[1]

    def _relay(self, now):
        if self.suppress["poses"]:
            return
        fresh = {s: p[:3] for s, p in self.poses.items() if now - p[3] <= POSE_FRESH_S}
        if not fresh:
            return
        # the dialect: its mocap frame; packed straight from the slots (no message objects)
        mavs = [self.mav.encode_payload(cls, payload)
                for cls, payload in P.pose_relay_payloads(fresh, self.mocap_frame)]
        if self.relay_on_frame and len(mavs) > 1:
            # a fleet of more than 8 boats: every message of the relay in one write
            if self.lease is not None:
                self.lease.frame()       # the last (largest) timestamp inside the reservation
            data = b"".join(XF.encode_frame(tx_frame_data(self.module, 0, XF.BROADCAST64, m),
                                            self.escaped) for m in mavs)
            self.ser.write(data)
            self.stats.bytes_out += len(data)
            self.stats.frames_out += len(mavs)
            if self.mav_tap is not None:
                for m in mavs:
                    self.mav_tap.tx(m)
        else:
            for m in mavs:
                self._broadcast_bytes(m)
        self.stats.relays_sent += len(mavs)

    def _read(self, now):
        n = self.ser.in_waiting
        if not n:
            return
        data = self.ser.read(n)
        self.stats.bytes_in += len(data)
        for fr in self.decoder.feed(data):
            self.stats.frames_in += 1
            if isinstance(fr, XF.AtResponse):
                self.at_answered = True
                self.module_check.on_answer(fr)
            elif isinstance(fr, (XF.TxStatus802, XF.TxStatus)):
                self._tx_status(fr, now)
            elif isinstance(fr, (XF.Rx64Packet, XF.RxPacket)):
                self._telemetry(fr.source64, fr.payload, now)
            elif isinstance(fr, XF.Rx16Packet):
                self.stats.rx16_frames += 1
                self.record.add("/events", self.clock.now_us, kind="rx16", source16=fr.source16)

    def _tx_status(self, fr, now):
        name = self._frame_boat.pop(fr.frame_id, None)
        ok = fr.status == 0 if isinstance(fr, XF.TxStatus802) else fr.delivery == 0
        if not ok:
            self.stats.tx_status_failed += 1
        if name is not None and not ok:
            self.boats[name].no_ack_reports += 1

    def _telemetry(self, source64, payload, now):
        if self.mav_tap is not None:
            self.mav_tap.rx(source64, payload)
        for msg in self.mav.feed(payload):
            boat = self.by_sysid.get(msg.get_srcSystem())
            if boat is None:
                continue
            if source64 != boat.address64:
                self.stats.unknown_sources[boat.name] = source64
            boat.heard_at_s = now
            boat.heard_from64 = source64
            name = msg.get_type()
            fields = {k: v for k, v in msg.to_dict().items() if k != "mavpackettype"}
            self.record.add("/station/rx", self.clock.now_us, boat=boat.system_id, message=name, **fields)
            if name == "HEARTBEAT":
                boat.last_heartbeat = fields
            elif name == "FLOTILLA_BOAT_STATUS":
                boat.last_status = fields
            self.on_message(boat, name, msg, fields, now)

    # --- readiness -----------------------------------------------------------
    def problems(self, now):
        """One line per reason the fleet is not ready (empty: ready)."""
        out = []
        if self.module_check.problem is not None:
            out.append(self.module_check.problem)
        if not self.at_answered:
            out.append(f"{self.label}: no answer to AT command SH in {now:.1f} s: the module is not "
                       f"in API mode {self.radio['api_mode']} (AP=0 transparent mode, or a "
                       "baud rate other than radio.baud)")
        for boat in self.boats.values():
            if boat.rigid_body_id not in self.bodies_seen:
                out.append(f"{boat.name}: rigid body {boat.rigid_body_id} not seen by the motion "
                           "capture (define it in Motive with that streaming id, or fix "
                           "team.boats.rigid_body_id)")
            elif boat.heard_at_s is None:
                if not self.at_answered:
                    continue          # the station's own radio is the cause, said above
                why = ""
                if self.stats.rx16_frames:
                    why = (f"; {self.stats.rx16_frames} frames came with 16-bit source addresses: "
                           "set MY=FFFE on every boat's XBee")
                elif boat.no_ack_reports:
                    why = (f"; its radio does not acknowledge {XF.format64(boat.address64)} "
                           "(TX status: no ACK): check team.boats.xbee_address")
                out.append(f"{boat.name}: no telemetry from system {boat.system_id} in {now:.1f} s"
                           f"{self.where}{why or ' (radio silent: check its XBee address, channel, PAN id and API mode)'}")
            elif boat.heard_from64 != boat.address64:
                out.append(f"{boat.name}: heard from XBee {XF.format64(boat.heard_from64)} but the "
                           f"mission says {XF.format64(boat.address64)}: fix team.boats.xbee_address")
        return out

    def check_ready(self, now):
        probs = self.problems(now)
        if probs:
            raise FleetNotReady("; ".join(probs))
        self.ready = True


class PutOff:
    """Should work that can wait (a record chunk, a .tlog flush, the collector) wait this pass?
    Yes while ``soon()`` (a relay is near: :meth:`RadioBridge.relay_soon`), but never for more
    than ``max_s`` seconds in a row on ``clock``: then it runs, and a new wait may begin. One
    radio's window is at most 2 ms + a frame period + the grace (about 19 ms at 120 Hz);
    the bound is for several radios whose windows fall apart and could cover every pass."""

    def __init__(self, soon, clock, max_s=MAX_PUT_OFF_S):
        self.soon, self.clock, self.max_s = soon, clock, float(max_s)
        self._since = None

    def __call__(self):
        if not self.soon():
            self._since = None
            return False
        t = self.clock.monotonic()
        if self._since is None:
            self._since = t
        if t - self._since < self.max_s - 1e-9:     # (clock steps that sum to it, in floats)
            return True
        self._since = None
        return False
