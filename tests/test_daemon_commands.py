"""CommandManager (ground_station/daemon/commands.py) on a fake clock and a seeded lossy link.

The fake boats follow docs/protocol.md's command-id rule (act on an id once,
answer a repeat with the first result, a repeated broadcast not at all); one
test puts the real MicroPython boat (in-process, CPython) behind the same
lossy link. No wall clock anywhere.
"""

import heapq
import re
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.mavlink.link import MavlinkEndpoint
from ground_station.daemon import commands as C

ROOT = Path(__file__).resolve().parents[1]
ACCEPTED, DENIED = 0, 2
IDLE, GO, ESTOP = 0, 1, 4
GO_CMD, ESTOP_CMD, RESUME_CMD, PAUSE_CMD = 17, 185, 400, 193


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class FakeBoat:
    """The boat's command rule (boat.py / boat.cpp) on decoded COMMAND_INTs."""

    def __init__(self, sysid):
        self.sysid = sysid
        self.state = IDLE
        self.task = None
        self.cmd = (0, 0, 0)            # last id, MAV_CMD, result
        self.executed = []              # ids acted on, in order
        self.repeats = 0

    def receive(self, msg):
        """-> an ACK (command, result, ref) or None."""
        if msg.target_system not in (0, self.sysid):
            return None
        cid = P.command_id_of(msg)
        if cid and (cid, msg.command) == self.cmd[:2]:
            self.repeats += 1
            return None if msg.target_system == 0 else (msg.command, self.cmd[2], cid)
        result = self._act(msg)
        self.executed.append(cid)
        if cid:
            self.cmd = (cid, msg.command, result)
        return msg.command, result, cid

    def _act(self, msg):
        if msg.command == ESTOP_CMD:
            self.state = ESTOP
        elif msg.command == RESUME_CMD:
            if self.state == ESTOP:
                self.state = IDLE
        elif self.state == ESTOP:
            return DENIED
        elif msg.command == GO_CMD:
            self.state, self.task = GO, int(msg.param1)
        elif msg.command == PAUSE_CMD:
            self.state = IDLE if msg.param1 == 0 else GO
        return ACCEPTED


class LossyLink:
    """Each frame is lost with probability ``loss`` each way, else delivered ``latency_s`` later
    plus up to ``jitter_s`` (a radio's MAC retries, a busy channel), in order per boat and way
    (one XBee link never reorders frames)."""

    def __init__(self, clock, boats, loss, seed, latency_s=0.02, jitter_s=0.0, status_s=1.0):
        self.clock = clock
        self.boats = {b.sysid: b for b in boats}
        self.loss = loss
        self.rng = np.random.default_rng(seed)
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.last = {}                  # (kind is up, sysid) -> last delivery time
        self.status_s = status_s
        self.next_status = {b.sysid: (i * 0.07) % status_s for i, b in enumerate(boats)}
        self.q = []                     # (t, n, kind, target, payload)
        self.n = 0
        self.sent = []                  # (t, target, command_id, command)
        self.mgr = None

    def send(self, target, msg):
        self.sent.append((self.clock(), target, P.command_id_of(msg), msg.command))
        for sysid in ([target] if target else list(self.boats)):
            if self.rng.random() >= self.loss:
                self._push(self.clock(), "up", sysid, msg)

    def _push(self, t, kind, sysid, payload):
        t += self.latency_s + (self.rng.uniform(0, self.jitter_s) if self.jitter_s else 0.0)
        way = (kind == "up", sysid)
        t = max(t, self.last.get(way, 0.0))
        self.last[way] = t
        heapq.heappush(self.q, (t, self.n, kind, sysid, payload))
        self.n += 1

    def run(self, until_s, dt=0.01):
        while self.clock.t < until_s - 1e-9:
            self.clock.t = round(self.clock.t + dt, 9)
            while self.q and self.q[0][0] <= self.clock.t + 1e-9:
                _, _, kind, sysid, payload = heapq.heappop(self.q)
                if kind == "up":
                    ack = self.boats[sysid].receive(payload)
                    if ack is not None and self.rng.random() >= self.loss:
                        self._push(self.clock.t, "ack", sysid, ack)
                elif kind == "ack":
                    self.mgr.on_ack(sysid, *payload)
                else:
                    self.mgr.on_status(sysid, payload)
            for sysid, t in self.next_status.items():
                if self.clock.t + 1e-9 >= t:
                    self.next_status[sysid] = t + self.status_s
                    if self.rng.random() >= self.loss:
                        self._push(self.clock.t, "status", sysid, self.boats[sysid].state)
            self.mgr.poll()


def fleet(n=4, loss=0.3, seed=1, jitter_s=0.0, **kw):
    clock = Clock()
    boats = [FakeBoat(s) for s in range(1, n + 1)]
    link = LossyLink(clock, boats, loss, seed, jitter_s=jitter_s)
    mgr = C.CommandManager(link.send, clock, **kw)
    link.mgr = mgr
    return clock, boats, link, mgr


def kinds(events, kind):
    return [e for e in events if e.kind == kind]


# --------------------------------------------------------------------- the wire

def test_command_id_travels_in_z_and_survives_packing():
    d = dialect()
    gs = d.MAVLink(None, srcSystem=255, srcComponent=190)
    for cid in (1, 2, 40100, 65535):
        for msg in (P.go_command(3, 1, 1.0, 2.0, 0.25, command_id=cid), P.estop_command(0, command_id=cid),
                    P.hold_command(3, command_id=cid), P.continue_command(3, command_id=cid),
                    P.resume_command(3, command_id=cid)):
            back = d.MAVLink(None).parse_buffer(bytes(msg.pack(gs)))[0]
            assert P.command_id_of(back) == cid     # float32 holds every 16-bit id exactly
    assert P.command_id_of(P.go_command(3, 1, 1.0, 2.0, 0.25)) == 0   # default: no id (legacy)
    for bad in (-1, 65536, 1.5, True, None):
        with pytest.raises(P.ProtocolError):
            P.hold_command(3, command_id=bad)
    msg = P.hold_command(3)
    for z, want in ((0.5, 0), (float("nan"), 0), (float("inf"), 0), (65536.0, 0), (7.0, 7)):
        msg.z = z
        assert P.command_id_of(msg) == want
    assert P.next_command_id(65535) == 1 and P.next_command_id(1) == 2


def test_boats_agree_with_the_protocol_on_the_id_range():
    text = (ROOT / "onboard" / "flotboat" / "config.py").read_text()
    assert int(re.search(r"^COMMAND_ID_MAX = const\((\d+)\)", text, re.M).group(1)) == P.COMMAND_ID_MAX
    header = (ROOT / "firmware" / "flotboat" / "config.h").read_text()
    assert int(re.search(r"#define FB_COMMAND_ID_MAX\s+(\d+)", header).group(1)) == P.COMMAND_ID_MAX


def test_a_retry_is_a_new_signed_frame_the_replay_window_accepts():
    """Why a retry cannot be the same bytes on a signed link, and why the id must be in the payload."""
    key = bytes(range(32))
    t = [1000.0]
    gs = MavlinkEndpoint(255, 190, signing_key=key, clock=lambda: t[0])
    boat = MavlinkEndpoint(3, 1, signing_key=key, clock=lambda: t[0])
    frames = []
    mgr = C.CommandManager(lambda target, msg: frames.append(gs.encode(msg)), lambda: t[0], first_id=500)
    mgr.hold(3)
    t[0] += C.RETRY_S
    mgr.poll()
    assert len(frames) == 2 and frames[0] != frames[1]
    first = boat.feed(frames[0])
    assert len(first) == 1
    # the same bytes again are never acted on twice: this endpoint counts them a duplicate
    # (the boats' own parser, a replay: its timestamp is not newer)
    assert boat.feed(frames[0]) == [] and boat.stats.duplicates == 1 and boat.stats.garbage_bytes == 0
    second = boat.feed(frames[1])
    assert len(second) == 1 and second[0].get_seq() != first[0].get_seq()
    assert P.command_id_of(second[0]) == P.command_id_of(first[0]) == 500


# --------------------------------------------------------------------- retries

def test_every_command_acted_on_once_at_30_percent_loss():
    clock, boats, link, mgr = fleet(n=4, loss=0.3, seed=7, jitter_s=0.4, attempts=25)
    rng = np.random.default_rng(3)
    issued = {b.sysid: [] for b in boats}
    for k in range(150):
        b = boats[k % 4].sysid
        kind = ("go", "hold", "continue")[int(rng.integers(3))]
        if kind == "go":
            cid = mgr.go(b, int(rng.integers(4)), 1.0, 1.0, 0.25)
        else:
            cid = mgr.hold(b) if kind == "hold" else mgr.continue_task(b)
        issued[b].append((cid, kind))
        link.run(clock.t + float(rng.uniform(0.01, 0.5)))
    link.run(clock.t + 30.0)
    events = mgr.pop_events()
    acked = {(e.boat, e.command_id) for e in kinds(events, "acked")}
    superseded = {(e.boat, e.command_id) for e in kinds(events, "superseded")}
    assert not kinds(events, "failed") and not mgr.unresponsive
    assert mgr.stats.retries > 50 and sum(b.repeats for b in boats) > 10   # ACKs were lost
    for boat in boats:
        assert len(boat.executed) == len(set(boat.executed)), "an id acted on twice"
        assert set(boat.executed) <= {cid for cid, _ in issued[boat.sysid]}, "a command acted on under another id"
        for cid, kind in issued[boat.sysid]:
            assert ((boat.sysid, cid) in acked) != ((boat.sysid, cid) in superseded), (cid, kind)
            if (boat.sysid, cid) in acked:
                assert cid in boat.executed
            if kind != "go":
                assert (boat.sysid, cid) in acked     # only gos are superseded
        assert not mgr.pending(boat.sysid)
    assert mgr.stats.stale_acks > 0   # ACKs of superseded gos (and late repeats) came back


def test_one_command_in_flight_per_boat_in_order():
    clock, boats, link, mgr = fleet(n=1, loss=0.0)
    a = mgr.hold(1)
    b = mgr.continue_task(1)
    c = mgr.resume(1)
    assert [s[2] for s in link.sent] == [a]       # the others wait for a's ACK
    link.run(1.0)
    assert [s[2] for s in link.sent] == [a, b, c]
    assert boats[0].executed == [a, b, c]
    assert [e.command_id for e in kinds(mgr.pop_events(), "acked")] == [a, b, c]


def test_unanswered_command_fails_after_its_attempts_and_the_boat_is_unresponsive():
    clock, boats, link, mgr = fleet(n=2, loss=0.0, attempts=4, retry_s=0.3)
    boats[0].receive = lambda msg: None          # boat 1 hears nothing
    a = mgr.hold(1)
    b = mgr.continue_task(1)
    other = mgr.hold(2)
    link.run(1.15)
    assert [s[0] for s in link.sent if s[2] == a] == pytest.approx([0.0, 0.3, 0.6, 0.9])
    assert not kinds(mgr.pop_events(), "failed")
    link.run(1.25)
    events = mgr.pop_events()
    assert [(e.kind, e.command_id, e.attempts) for e in events if e.boat == 1] == \
        [("failed", a, 4), ("unresponsive", a, 4)]
    assert mgr.unresponsive == {1}
    assert link.sent[-1][2] == b                 # the next command gets its own attempts
    assert [e.command_id for e in kinds(events, "acked")] == []
    assert other in boats[1].executed and 2 not in mgr.unresponsive
    link.run(2.45)
    events = mgr.pop_events()
    assert kinds(events, "failed")[0].command_id == b
    assert not kinds(events, "unresponsive")     # reported once
    mgr.on_status(1, IDLE)                        # telemetry only: it still hears nothing
    assert mgr.unresponsive == {1}
    mgr.on_ack(1, PAUSE_CMD, ACCEPTED, 999)       # it answers again (whatever the id)
    assert mgr.unresponsive == set()


def test_a_go_is_never_given_up_it_is_resent_slowly_until_acknowledged():
    """A go past its attempts (the boat deaf for 6 s: a radio link down) is not dropped: the
    boat is reported unresponsive once and the same id goes out every slow_retry_s until the
    boat hears again; it is acted on once and acknowledged."""
    clock, boats, link, mgr = fleet(n=1, loss=0.0, attempts=4, retry_s=0.3, slow_retry_s=1.0)
    hear = boats[0].receive
    boats[0].receive = lambda msg: None          # deaf until 6 s
    go = mgr.go(1, 2, 1.0, 1.0, 0.25)
    link.run(6.0)
    events = mgr.pop_events()
    assert [(e.kind, e.command_id) for e in events] == [("unresponsive", go)]
    assert not kinds(events, "failed") and mgr.stats.failed == 0 and mgr.unresponsive == {1}
    times = [s[0] for s in link.sent if s[2] == go]
    assert times == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.9, 2.9, 3.9, 4.9, 5.9])
    assert len(link.sent) == len(times)
    boats[0].receive = hear
    link.run(8.0)
    events = mgr.pop_events()
    assert [e.command_id for e in kinds(events, "acked")] == [go]
    assert boats[0].executed == [go] and boats[0].task == 2 and boats[0].repeats == 0
    assert mgr.unresponsive == set() and mgr.stats.failed == 0
    # a newer go or a stop still supersedes it
    boats[0].receive = lambda msg: None
    stuck = mgr.go(1, 1, 1.0, 1.0, 0.25)
    link.run(12.0)
    hold = mgr.hold(1)
    assert [(e.kind, e.command_id) for e in mgr.pop_events() if e.kind == "superseded"] == [("superseded", stuck)]
    assert mgr.pending(1)[0].command_id == hold


def test_an_ack_for_an_old_id_is_ignored():
    clock, boats, link, mgr = fleet(n=1, loss=0.0, retry_s=0.3)
    boats[0].receive = lambda msg: None
    old = mgr.go(1, 0, 1.0, 1.0, 0.25)
    new = mgr.go(1, 1, 2.0, 1.0, 0.25)
    assert [e.command_id for e in kinds(mgr.pop_events(), "superseded")] == [old]
    assert mgr.on_ack(1, GO_CMD, ACCEPTED, old) is False
    assert mgr.on_ack(1, PAUSE_CMD, ACCEPTED, new) is False   # right id, other MAV_CMD
    assert mgr.stats.stale_acks == 2 and [c.command_id for c in mgr.pending(1)] == [new]
    clock.t = 0.3
    mgr.poll()
    assert link.sent[-1][2] == new               # still retried
    assert mgr.on_ack(1, GO_CMD, ACCEPTED, new) is True
    assert not mgr.pending(1)
    assert [(e.command_id, e.result) for e in kinds(mgr.pop_events(), "acked")] == [(new, ACCEPTED)]


def test_a_newer_command_supersedes_unacked_gos_only():
    clock, boats, link, mgr = fleet(n=1, loss=0.0)
    boats[0].receive = lambda msg: None
    hold = mgr.hold(1)
    go1 = mgr.go(1, 0, 1.0, 1.0, 0.25)           # queued behind the hold
    go2 = mgr.go(1, 1, 2.0, 1.0, 0.25)           # replaces go1 in the queue
    assert [c.command_id for c in mgr.pending(1)] == [hold, go2]
    mgr.on_ack(1, PAUSE_CMD, ACCEPTED, hold)
    assert link.sent[-1][2] == go2               # sent at once
    stop = mgr.hold(1)                            # a stop makes the go in flight moot
    assert [c.command_id for c in mgr.pending(1)] == [stop] and link.sent[-1][2] == stop
    assert [e.command_id for e in kinds(mgr.pop_events(), "superseded")] == [go1, go2]


def test_ids_come_from_one_counter_and_wrap_past_zero():
    clock, boats, link, mgr = fleet(n=2, loss=0.0, first_id=65534)
    ids = [mgr.hold(1), mgr.hold(2), mgr.estop_all([1, 2]), mgr.hold(1)]
    assert ids == [65534, 65535, 1, 2]
    with pytest.raises(ValueError):
        C.CommandManager(link.send, clock, first_id=0)


# --------------------------------------------------------------------- e-stop

def test_estop_burst_repeats_one_broadcast_and_nothing_overtakes_it():
    assert 0.3 ** C.ESTOP_COPIES <= 2e-8
    clock, boats, link, mgr = fleet(n=3, loss=0.0)
    boats[0].receive = lambda msg: None
    go = mgr.go(1, 0, 1.0, 1.0, 0.25)
    eid = mgr.estop_all([1, 2, 3])
    cancelled = kinds(mgr.pop_events(), "cancelled")
    assert [e.command_id for e in cancelled] == [go] and not mgr.pending(1)
    resume = mgr.resume(2)                       # asked during the burst: waits for the last copy
    link.run(0.5, dt=0.002)
    copies = [s for s in link.sent if s[2] == eid]
    assert len(copies) == C.ESTOP_COPIES and all(s[1] == 0 and s[3] == ESTOP_CMD for s in copies)
    gaps = np.diff([s[0] for s in copies])
    assert (gaps >= C.ESTOP_SPACING_S - 1e-9).all()
    later = [s for s in link.sent if s[2] == resume]
    assert later and later[0][0] >= copies[-1][0]
    assert boats[1].executed.count(eid) == 1 and boats[1].repeats == C.ESTOP_COPIES - 1
    assert boats[1].state == IDLE and resume in boats[1].executed   # resumed after the burst
    assert boats[2].state == ESTOP


def test_estop_confirmed_from_telemetry_and_unconfirmed_boats_get_a_unicast_estop():
    clock, boats, link, mgr = fleet(n=3, loss=0.0)
    deaf = boats[2]
    deaf.receive = lambda msg: None              # hears nothing, still reports IDLE
    eid = mgr.estop_all([1, 2, 3])
    link.run(0.3)
    # ACKs of the first copy and the telemetry confirm boats 1 and 2
    confirmed = {e.boat for e in kinds(mgr.pop_events(), "estop_confirmed")}
    assert confirmed == {1, 2} and mgr.estop_waiting == {3}
    link.run(0.5 + C.ESTOP_CONFIRM_S)
    events = mgr.pop_events()
    assert [e.boat for e in kinds(events, "estop_unconfirmed")] == [3]
    unicast = [s for s in link.sent if s[1] == 3]
    assert unicast and unicast[0][3] == ESTOP_CMD and unicast[0][2] != eid
    link.run(10.0)
    events = mgr.pop_events()
    assert [(e.kind, e.boat) for e in events if e.kind in ("failed", "unresponsive")] == \
        [("failed", 3), ("unresponsive", 3)]


def test_estop_confirmed_by_status_alone():
    clock, boats, link, mgr = fleet(n=1, loss=0.0)
    mgr.estop_all([1, 2])
    mgr.on_status(2, ESTOP)                       # no ACK from 2: its status says ESTOP
    assert 2 not in mgr.estop_waiting
    mgr.on_status(1, GO)                          # (nothing delivered yet: the link did not run)
    assert mgr.estop_waiting == {1}


def test_resume_drops_the_pending_estop_confirmation():
    clock, boats, link, mgr = fleet(n=1, loss=0.0)
    boats[0].receive = lambda msg: None
    mgr.estop_all([1])
    link.run(0.2)
    mgr.resume(1)
    link.run(5.0)
    assert not kinds(mgr.pop_events(), "estop_unconfirmed")
    assert not [s for s in link.sent if s[1] == 1 and s[3] == ESTOP_CMD]


def test_estop_reaches_every_boat_at_30_percent_loss():
    for seed in range(5):
        clock, boats, link, mgr = fleet(n=16, loss=0.3, seed=seed)
        for b in boats:
            mgr.go(b.sysid, 0, 1.0, 1.0, 0.25)
        link.run(1.0)
        mgr.estop_all([b.sysid for b in boats])
        link.run(6.0)
        assert all(b.state == ESTOP for b in boats)
        assert not mgr.estop_waiting
        assert all(b.executed.count(link.sent[-1][2]) <= 1 for b in boats)


# --------------------------------------------------------------------- the real boat

def test_the_micropython_boat_acts_once_behind_a_lossy_link():
    """CommandManager -> MAVLink frames -> XBee RX64 -> the onboard Boat (CPython), 30 % loss each way."""
    from drivers.xbee import frames as XF
    from drivers.xbee.decoder import FrameDecoder
    from hil_tests.agents.inprocess import HostAgent

    t = [0.0]
    rng = np.random.default_rng(11)
    gs = MavlinkEndpoint(255, 190)
    agent = HostAgent(system_id=3)
    agent.start()
    executed = []
    on_command = agent.boat._on_command

    def counting(m):
        executed.append(int(m["z"]))
        return on_command(m)

    agent.boat._on_command = counting
    up = []

    def send(target, msg):
        if rng.random() >= 0.3:
            up.append(XF.encode_frame(XF.rx64_packet(0x0013A20040000001, gs.encode(msg)), escaped=True))

    mgr = C.CommandManager(send, lambda: t[0], first_id=30000)
    dec = FrameDecoder(escaped=True)
    pose = P.pose_relay_messages({3: (1.0, 1.0, 0.0)}, 0)[0]
    ids = []
    for step in range(1200):                     # 60 s in 50 ms steps
        t[0] = step * 0.05
        if step % 100 == 10:
            ids.append(mgr.go(3, step // 100 % 4, 1.0 + step // 100 % 2, 1.0, 0.25))
        if step % 100 == 60:
            ids.append(mgr.hold(3))
        mgr.poll()
        rx = b"".join(up)
        up.clear()
        rx += XF.encode_frame(XF.rx64_packet(0x0013A20040000001, gs.encode(pose)), escaped=True)
        obs = agent.step(50, rx)
        for fr in dec.feed(obs.tx):
            if rng.random() < 0.3:
                continue
            for m in gs.feed(fr.payload):
                if m.get_type() == "COMMAND_ACK":
                    mgr.on_ack(3, m.command, m.result, m.result_param2)
                elif m.get_type() == "FLOTILLA_BOAT_STATUS":
                    mgr.on_status(3, m.state)
    agent.close()
    events = mgr.pop_events()
    acked = [e.command_id for e in kinds(events, "acked")]
    superseded = [e.command_id for e in kinds(events, "superseded")]
    assert sorted(acked + superseded) == ids and not kinds(events, "failed")
    assert mgr.stats.retries > 5
    assert len(executed) == len(set(executed))                # no id acted on twice
    assert set(acked) <= set(executed) <= set(ids)            # and none under a new id
    assert len(executed) < mgr.stats.sent                     # repeats reached the boat and were not acted on
