"""The radio bridge as a component: the serial port on one side, the bus on the other.

In: the station's XBee (a serial-like port), ``flotilla/<site>/mocap``
(poses to relay), ``cmd/<boat>`` (:class:`~drivers.bus.Command`: go to a
task; :class:`~drivers.bus.Order`: hold, continue, resume, estop),
``operator`` (the operator desk's orders, taken for this bridge's boats:
:mod:`.operator_orders`) and under ``switching: onboard`` ``switching/*``
(:mod:`.onboard_relay`). Out: the serial port (pose relay, GCS heartbeat,
commands, the onboard broadcasts), ``telemetry/<boat>``
(:class:`~drivers.bus.Telemetry`: every status or heartbeat a boat sends,
and each acknowledgement at once: ``last_seq`` is the bus seq of the last
command the boat acknowledged, counter ``failed_seq`` the last it never did),
``outcome/<boat>`` (what became of an operator order) and ``switch/<boat>``
(a boat's own switch reports).

The wire is :class:`~ground_station.daemon.radio_bridge.RadioBridge`
unchanged (fed its mocap frames from the bus); the reliable delivery is the
:class:`~ground_station.daemon.commands.CommandManager` (command ids,
retries until the ACK), here because it is the one thing that must know
every frame this radio sends: one id counter per radio, so that its own
holds never reuse an id the allocation's commands took.

A mission with several coordinator radios (``radios``) runs one of these per
radio (``radio_index``): its own serial port, its own boats (the pose relay
carries only theirs, commands reach only them, every other boat's intents
are ignored), its own command ids, its own MAVLink signing stream (link id =
the radio's index) and its own heartbeat on the bus, as node ``radioK``
(:func:`radio_nodes`; one radio keeps the node name ``radio``).

Its heartbeat says ``ready`` once its fleet checks pass (module answering,
every rigid body seen, every boat heard from its address); the allocation
waits for that to start. Safe reaction: when the allocation has not been
heard for ``ALLOCATION_GRACE_S`` it holds every boat (motors off, task
kept; a boat would fail safe by itself 3 s after the relay stops, this is
sooner and on purpose), and when it is back sends each boat the last go it
had for it, so the boats circle again where the allocation counts them.
"""

from __future__ import annotations

from drivers.bus import keys as K
from drivers.bus.messages import Command, Order, Telemetry
from drivers.mavlink import dialect
from drivers.mavlink import messages as P

from ..commands import CommandManager
from ..radio_bridge import RadioBridge
from ..resume import Lease
from .liveness import Presence
from .onboard_relay import OnboardRelay
from .operator_orders import OperatorOrders

NODE = "radio"
ALLOCATION_GRACE_S = 1.0
_LABELS = {}


def radio_nodes(mission):
    """The bus node of each radio bridge: ``["radio"]`` for one radio, else
    ``["radio0", "radio1", ...]``."""
    n = len(mission.radio_list)
    return [NODE] if n == 1 else [f"{NODE}{k}" for k in range(n)]


def radio_label(mission, k):
    """How readiness lines name radio ``k``: ``station radio`` when it is the only one."""
    radios = mission.radio_list
    if len(radios) == 1:
        return "station radio"
    r = radios[k]
    return f"radio {k} ({r['port']}, channel {r['channel']})"


def state_label(state):
    """The bus label of a FLOTILLA_BOAT_STATE value: ``"circle"``, ``"estop"``, ... (the
    dialect's names, lower case); ``"unknown"`` for a value the dialect does not have."""
    if not _LABELS:
        for value, entry in dialect().enums["FLOTILLA_BOAT_STATE"].items():
            if entry.name.startswith("FLOTILLA_BOAT_STATE_") and not entry.name.endswith("ENUM_END"):
                _LABELS[value] = entry.name.removeprefix("FLOTILLA_BOAT_STATE_").lower()
    return _LABELS.get(state, "unknown")


class _BusFrame:
    __slots__ = ("frame_number", "timestamp_s", "poses")

    def __init__(self, msg):
        self.frame_number = msg.frame_number
        self.timestamp_s = msg.t_s
        self.poses = {p.body_id: p for p in msg.poses}


class BusMocapSource:
    """The ``poll(0)`` a RadioBridge reads, over a bus subscriber to ``mocap``."""

    def __init__(self, sub):
        self.sub = sub
        self._frames = []
        self._next = 0

    def poll(self, timeout_s=0.0):
        if self._next >= len(self._frames):
            self._frames, self._next = self.sub.drain(), 0
            if not self._frames:
                return None
        _key, msg = self._frames[self._next]
        self._next += 1
        return _BusFrame(msg)


class RadioComponent(RadioBridge):
    """See the module docstring. ``first_id``: the first command id (1..65535), drawn at
    random by the caller so that a restarted station does not reuse a boat's last id."""

    def __init__(self, mission, bus, serial, clock, record, key=None, first_id=1,
                 ready_timeout_s=10.0, module="xbee-802.15.4", boats=None, signing_clock=None,
                 node=None, allocation_grace_s=ALLOCATION_GRACE_S, radio_index=None):
        """``radio_index``: which of the mission's radios this is (its settings, its boats,
        its node name, its signing link id); None: the mission's one ``radio`` with
        ``boats`` (default every boat) as node ``node`` (default ``radio``)."""
        radio, link_id, label = None, 0, "station radio"
        if radio_index is not None:
            from ...mission.radios import boats_of

            k = int(radio_index)
            radio, link_id, label = mission.radio_list[k], k, radio_label(mission, k)
            if boats is None:
                boats = boats_of(mission, k) if mission.boats else None
            if node is None:
                node = radio_nodes(mission)[k]
        super().__init__(mission, serial, BusMocapSource(bus.subscriber(K.mocap(bus.site))), clock,
                         record, key=key, ready_timeout_s=ready_timeout_s, module=module,
                         boats=boats, signing_clock=signing_clock, radio=radio, link_id=link_id,
                         label=label)
        node = NODE if node is None else node
        self.index = 0 if radio_index is None else int(radio_index)
        if len(mission.radio_list) > 1:
            self.where = f" on radio {self.index} (channel {self.radio['channel']})"
        site = bus.site
        self.cmds = CommandManager(self.send, clock.monotonic, first_id=first_id)
        # ids and signing timestamps reserved ahead in the record, for a restarted station
        # (flotilla run --resume: docs/daemon.md, "Resuming a killed run")
        self.lease = Lease(self, record, clock)
        self.cmds.on_new_id = self.lease.take_id
        self._intents = bus.subscriber(K.cmd_all(site))
        self._tel = {name: bus.publisher(K.telemetry(site, name)) for name in self.boats}
        self.presence = Presence(bus, node, watch=("allocation", "mocap"))
        self.allocation_grace_s = float(allocation_grace_s)
        self._seq_of = {}                                   # command id -> (boat, bus seq)
        self.acked_seq = {name: 0 for name in self.boats}
        self.failed_seq = {name: 0 for name in self.boats}
        self.last_go = {name: None for name in self.boats}  # the last Command per boat
        self._state = {name: ("idle", -1) for name in self.boats}
        self.holding = False         # every boat held because the allocation is gone
        self.ignored_intents = 0
        self.stopped = {}            # boat -> why the operator stopped it: its gos wait for release
        self.withheld_gos = 0        # gos not sent because the operator had stopped the boat
        self.message_hooks = []      # f(boat, name, msg, fields, now) after each boat message
        self.event_hooks = []        # f(CommandEvent) for each command manager event
        self.operator_orders = OperatorOrders(self, bus)      # hold, estop, release for its boats
        self.onboard = (OnboardRelay(self, bus) if (getattr(mission, "switching", None) or {})
                        .get("mode") == "onboard" else None)  # broadcasts and switch reports

    # --- the boats' side ---------------------------------------------------------
    def on_message(self, boat, name, msg, fields, now):
        if name == "FLOTILLA_BOAT_STATUS":
            self._telemetry_out(boat.name, fields["state"], fields["task"], now)
            self.cmds.on_status(boat.system_id, fields["state"])
        elif name == "HEARTBEAT":
            state, task, _fs = P.decode_custom_mode(msg.custom_mode)
            self._telemetry_out(boat.name, state, task, now)
            self.cmds.on_status(boat.system_id, state)
        elif name == "COMMAND_ACK":
            self.cmds.on_ack(boat.system_id, msg.command, msg.result, msg.result_param2)
        for hook in self.message_hooks:
            hook(boat, name, msg, fields, now)

    def _telemetry_out(self, name, state, task, now):
        self._state[name] = (state_label(state),
                             -1 if task == P.TASK_NONE else int(task))
        self._publish(name, now)

    def telemetry_state(self, name):
        """The boat's state label from its last status or heartbeat ("estop", "circle", ...)."""
        return self._state[name][0]

    def _publish(self, name, now):
        """``t_s``: when the boat was last heard (this bridge's clock; -1 never), not now: a
        telemetry message sent for an ACK or a failed command is not the boat talking, so
        it must not keep a boat whose radio went quiet from turning silent."""
        label, task = self._state[name]
        heard = self.boats[name].heard_at_s
        self._tel[name].put(Telemetry(-1.0 if heard is None else float(heard), label, task,
                                      self.acked_seq[name],
                                      (("failed_seq", self.failed_seq[name]),)))

    # --- the bus side --------------------------------------------------------------
    def tick(self, now):
        self.operator_orders.tick(now)     # first: a go that came with a hold must not undo it
        for key, msg in self._intents.drain():
            self._intent(K.boat_of(key), msg)
        if self.onboard is not None:
            self.onboard.tick(now)
        if not self.ready and not self.problems(now):
            self.ready = True
        for ch in self.presence.step(now, ready=self.ready):
            self.record.add("/daemon/peer", self.clock.now_us, node=self.presence.node,
                            peer=ch.node, alive=ch.alive, why=ch.why)
            if ch.node == "allocation" and ch.alive and self.holding:
                self._allocation_back(now)
            if ch.node == "allocation" and not ch.alive:
                self.operator_orders.forget()  # nobody waits for those outcomes any more
        alloc = self.presence.peers["allocation"]
        if not alloc.alive and alloc.lost_s is not None and not self.holding \
                and now - alloc.heard_s >= self.allocation_grace_s:
            self._allocation_gone(now)
        self.cmds.poll()
        self.lease.tick()
        for ev in self.cmds.pop_events():
            self.record.add("/daemon/command", self.clock.now_us, event=ev.kind, boat=ev.boat,
                            command_id=ev.command_id, command=ev.command_kind, result=ev.result,
                            attempts=ev.attempts)
            for hook in self.event_hooks:
                hook(ev)
            if ev.kind in ("acked", "failed"):
                name, seq = self._seq_of.pop(ev.command_id, (None, 0))
                if name is not None and seq:
                    table = self.acked_seq if ev.kind == "acked" else self.failed_seq
                    table[name] = max(table[name], seq)
                    self._publish(name, now)

    def _intent(self, name, msg):
        link = self.boats.get(name)
        if link is None:
            self.ignored_intents += 1          # another radio's boat
            return
        sysid = link.system_id
        if isinstance(msg, Command):
            self.last_go[name] = msg
            if name in self.stopped:
                # the operator held or e-stopped it (an order that may have crossed the bus
                # before this go): its release sends the go to the commanded task
                self.withheld_gos += 1
                return
            cid = self.cmds.go(sysid, msg.task, msg.x_m, msg.y_m, msg.radius_m)
        elif isinstance(msg, Order):
            if msg.kind in ("hold", "estop"):
                self.last_go[name] = None
            cid = {"hold": self.cmds.hold, "continue": self.cmds.continue_task,
                   "resume": self.cmds.resume, "estop": self.cmds.estop}[msg.kind](sysid)
        else:
            self.ignored_intents += 1
            return
        self._seq_of[cid] = (name, msg.seq)

    def _allocation_gone(self, now):
        self.holding = True
        self.record.add("/daemon/safety", self.clock.now_us, node=self.presence.node,
                        action="hold_all", reason="allocation lost")
        for link in self.boats.values():
            self.cmds.hold(link.system_id)

    def _allocation_back(self, now):
        self.holding = False
        self.record.add("/daemon/safety", self.clock.now_us, node=self.presence.node,
                        action="resume_tasks", reason="allocation back")
        for name, go in self.last_go.items():
            if go is not None and name not in self.stopped:
                self.cmds.go(self.boats[name].system_id, go.task, go.x_m, go.y_m, go.radius_m)

    def close(self):
        self.presence.close()
