"""A scripted ground station for the lockstep HIL: the daemon's radio bridge, no allocator.

:class:`~ground_station.daemon.radio_bridge.RadioBridge` does the wire
(pose relay, heartbeat, telemetry, readiness); this adds scripted commands,
sent through the daemon's own command manager
(:class:`~ground_station.daemon.commands.CommandManager`: a command id,
retried as new frames with the same id until the boat's COMMAND_ACK of that
id, docs/protocol.md). The tests
that need exact command timing use it; ``flotilla run --sim`` puts the
daemon's allocator in its place.

Command script entries: ``{at_s, send: go|estop|resume|hold|continue,
boat: NAME|all, task: NAME (go), clockwise: bool, radius_m}``.
"""

from __future__ import annotations

from ground_station.daemon.commands import CommandManager
from ground_station.daemon.radio_bridge import FleetNotReady, RadioBridge

HilReadinessError = FleetNotReady      # the name the HIL tests know


class ScriptedStation(RadioBridge):
    def __init__(self, mission, serial, mocap, clock, record, key=None, script=(),
                 ready_timeout_s=5.0, module="xbee-802.15.4"):
        super().__init__(mission, serial, mocap, clock, record, key=key,
                         ready_timeout_s=ready_timeout_s, module=module)
        self.script = sorted(script, key=lambda e: e["at_s"])
        self._next_event = 0
        self.cmds = CommandManager(self.send, clock.monotonic)   # fresh boats: ids from 1

    def tick(self, now):
        while self._next_event < len(self.script) and self.script[self._next_event]["at_s"] <= now + 1e-9:
            self.command(self.script[self._next_event])
            self._next_event += 1
        self.cmds.poll()
        self._report()

    def on_message(self, boat, name, msg, fields, now):
        if name == "COMMAND_ACK":
            self.cmds.on_ack(boat.system_id, msg.command, msg.result, msg.result_param2)
        elif name == "FLOTILLA_BOAT_STATUS":
            self.cmds.on_status(boat.system_id, fields["state"])

    def _report(self):
        st = self.cmds.stats
        self.stats.command_retries = st.retries
        for ev in self.cmds.pop_events():
            name = self.by_sysid[ev.boat].name
            if ev.kind == "acked":
                self.stats.commands_acked += 1
                self.record.add("/events", self.clock.now_us, kind="ack", boat=name,
                                command_id=ev.command_id, result=ev.result, attempts=ev.attempts)
            elif ev.kind == "failed":
                self.stats.commands_failed += 1
                self.record.add("/events", self.clock.now_us, kind="command_failed", boat=name,
                                command_id=ev.command_id)

    def command(self, ev):
        """Send one scripted command (see module docstring); returns the command ids used."""
        kind = ev["send"]
        names = list(self.boats) if ev.get("boat", "all") == "all" else [ev["boat"]]
        ids = []
        for name in names:
            sysid = self.boats[name].system_id
            if kind == "go":
                index, (x, y) = self.tasks[ev["task"]]
                cid = self.cmds.go(sysid, index, x, y, ev.get("radius_m", self.mission.circle_radius_m),
                                   clockwise=bool(ev.get("clockwise", False)))
            else:
                cid = {"estop": self.cmds.estop, "resume": self.cmds.resume, "hold": self.cmds.hold,
                       "continue": self.cmds.continue_task}[kind](sysid)
            self.stats.commands_sent += 1
            self.record.add("/station/tx", self.clock.now_us, kind=kind, boat=name, command_id=cid,
                            task=ev.get("task"), radius_m=ev.get("radius_m"),
                            clockwise=bool(ev.get("clockwise", False)))
            ids.append(cid)
        return ids
