"""A scripted ground station for the lockstep HIL: the daemon's radio bridge, no allocator.

:class:`~ground_station.daemon.radio_bridge.RadioBridge` does the wire
(pose relay, heartbeat, telemetry, readiness); this adds scripted commands:
COMMAND_INT unicast with a command id, retried as new frames with the same
id until the boat's COMMAND_ACK of that id (docs/protocol.md). The tests
that need exact command timing use it; ``flotilla run --sim`` puts the
daemon's allocator in its place.

Command script entries: ``{at_s, send: go|estop|resume|hold|continue,
boat: NAME|all, task: NAME (go), clockwise: bool, radius_m}``.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mavlink import messages as P
from ground_station.daemon.radio_bridge import (BoatLink, FleetNotReady, RadioBridge,  # noqa: F401
                                                StationStats)

COMMAND_RETRY_S = 0.3
COMMAND_ATTEMPTS = 10
HilReadinessError = FleetNotReady      # the name the HIL tests know


@dataclass
class Pending:
    boat: str
    seq: int
    command: int
    msg: object
    sent_at_s: float
    attempts: int = 1
    frame_id: int = 0
    command_id: int = 0


class ScriptedStation(RadioBridge):
    def __init__(self, mission, serial, mocap, clock, record, key=None, script=(),
                 ready_timeout_s=5.0, module="xbee-802.15.4"):
        super().__init__(mission, serial, mocap, clock, record, key=key,
                         ready_timeout_s=ready_timeout_s, module=module)
        self.script = sorted(script, key=lambda e: e["at_s"])
        self._next_event = 0
        self.pending = {}        # command id -> Pending
        self._command_id = 0     # the last command id used (fresh boats: any start will do)

    def tick(self, now):
        while self._next_event < len(self.script) and self.script[self._next_event]["at_s"] <= now + 1e-9:
            self.command(self.script[self._next_event])
            self._next_event += 1
        self._retry(now)

    def on_message(self, boat, name, msg, fields, now):
        if name != "COMMAND_ACK":
            return
        p = self.pending.get(msg.result_param2)
        if p is not None and p.boat == boat.name and p.command == msg.command:
            del self.pending[msg.result_param2]
            self.stats.commands_acked += 1
            self.record.add("/events", self.clock.now_us, kind="ack", boat=boat.name,
                            seq=p.seq, command_id=p.command_id, result=msg.result,
                            attempts=p.attempts)

    # --- commands ------------------------------------------------------------
    def command(self, ev):
        """Send one scripted command (see module docstring); returns the seqs used."""
        kind = ev["send"]
        names = list(self.boats) if ev.get("boat", "all") == "all" else [ev["boat"]]
        seqs = []
        for name in names:
            boat = self.boats[name]
            cid = self._command_id = P.next_command_id(self._command_id)
            if kind == "go":
                index, (x, y) = self.tasks[ev["task"]]
                msg = P.go_command(boat.system_id, index, x, y,
                                   ev.get("radius_m", self.mission.circle_radius_m),
                                   clockwise=bool(ev.get("clockwise", False)), command_id=cid)
            else:
                msg = {"estop": P.estop_command, "resume": P.resume_command,
                       "hold": P.hold_command, "continue": P.continue_command}[kind](
                           boat.system_id, command_id=cid)
            seq = self.send(boat.system_id, msg)
            self.pending[cid] = Pending(name, seq, msg.command, msg, self.clock.monotonic(), 1, 0, cid)
            self.stats.commands_sent += 1
            self.record.add("/station/tx", self.clock.now_us, kind=kind, boat=name, seq=seq,
                            command_id=cid, task=ev.get("task"), radius_m=ev.get("radius_m"),
                            clockwise=bool(ev.get("clockwise", False)))
            seqs.append(seq)
        return seqs

    def _retry(self, now):
        for cid, p in list(self.pending.items()):
            if now - p.sent_at_s < COMMAND_RETRY_S:
                continue
            del self.pending[cid]
            if p.attempts >= COMMAND_ATTEMPTS:
                self.stats.commands_failed += 1
                self.record.add("/events", self.clock.now_us, kind="command_failed", boat=p.boat,
                                seq=p.seq, command_id=cid)
                continue
            # the same command and id in a new frame (a new seq)
            new_seq = self.send(self.boats[p.boat].system_id, p.msg)
            self.pending[cid] = Pending(p.boat, new_seq, p.command, p.msg, now, p.attempts + 1, 0, cid)
            self.stats.command_retries += 1
