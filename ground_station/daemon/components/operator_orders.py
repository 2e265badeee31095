"""A radio bridge's side of operator control: the desk's orders for its own boats.

In: ``flotilla/<site>/operator`` (:class:`~drivers.bus.messages.OperatorOrder`
from the operator desk, :mod:`ground_station.daemon.operator`). Out:
``outcome/<boat>`` (:class:`~drivers.bus.messages.OperatorOutcome`, one per
boat of an order, when it is settled).

Every radio bridge hears every order and takes the ones for its boats: an
order to ``all`` is carried out by each bridge for the boats it has (an
e-stop of the fleet is each radio's own broadcast burst), an order to one
boat by the bridge that has it; the others ignore it. So with several radios
nobody routes: the desk addresses boats, not radios, and expects one outcome
per boat, whichever bridge sends it.

What each order does here (the command manager's ids and retries):

* ``hold``: a hold command; the outcome ``held`` on its ACK;
* ``estop`` to ``all``: the burst (:meth:`CommandManager.estop_all`); to a
  boat: a unicast e-stop retried until its ACK; ``confirmed`` by the ACK of
  either or a status saying ESTOP after it (the command manager's
  ``estop_confirmed``);
* ``release``: a resume first when the boat was e-stopped (by the operator,
  or its telemetry says ESTOP), then a go to the last task the allocation
  sent it (``RadioComponent.last_go``); ``released`` on the go's ACK, or on
  the ACK of a newer go from the allocation that supersedes it; at once when
  there is no go to send (before the start).

Otherwise ``denied`` (the boat refused), ``failed`` (never acknowledged),
``superseded`` or ``cancelled``. A boat the operator held or e-stopped is in
the bridge's ``stopped`` until its release: the allocation's gos for it are
withheld (a go that crossed the bus after the hold must not undo it).
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.bus import keys as K
from drivers.bus.messages import OperatorOrder, OperatorOutcome

MAV_RESULT_ACCEPTED = 0


@dataclass
class _Wait:
    action_id: int
    want: str                 # held, confirmed, released
    cid: int | None           # the command id whose ACK settles it (None: the e-stop burst)


class OperatorOrders:
    """The operator orders of ``radio`` (a RadioComponent) on ``bus``."""

    def __init__(self, radio, bus):
        self.radio = radio
        site = bus.site
        self._sub = bus.subscriber(K.operator(site))
        self._out = {name: bus.publisher(K.outcome(site, name)) for name in radio.boats}
        self._names = {link.system_id: name for name, link in radio.boats.items()}
        self._waits = {name: [] for name in radio.boats}
        self.orders = 0              # orders taken for this bridge's boats
        radio.event_hooks.append(self.on_event)

    def tick(self, now):
        for _key, msg in self._sub.drain():
            if type(msg) is OperatorOrder:
                self._apply(msg, now)

    def _apply(self, order, now):
        r = self.radio
        names = list(r.boats) if order.target == "all" else \
            [order.target] if order.target in r.boats else []
        if not names:
            return                                   # another radio's boat
        self.orders += 1
        r.record.add("/daemon/operator_order", r.clock.now_us, node=r.presence.node,
                     action_id=order.action_id, kind=order.kind, target=order.target)
        cmds, stopped = r.cmds, r.stopped
        if order.kind == "hold":
            for name in names:
                stopped.setdefault(name, "hold")
                self._wait(name, order, "held", cmds.hold(r.boats[name].system_id))
        elif order.kind == "estop" and order.target == "all":
            cmds.estop_all([r.boats[n].system_id for n in names])
            for name in names:
                stopped[name] = "estop"
                self._wait(name, order, "confirmed", None)
        elif order.kind == "estop":
            stopped[names[0]] = "estop"
            self._wait(names[0], order, "confirmed", cmds.estop(r.boats[names[0]].system_id))
        else:
            for name in names:
                self._release(name, order, now)

    def _release(self, name, order, now):
        r = self.radio
        sysid = r.boats[name].system_id
        cid = None
        if r.stopped.pop(name, None) == "estop" or r.telemetry_state(name) == "estop":
            cid = r.cmds.resume(sysid)               # leaves the latch: the boat idles
        go = r.last_go.get(name)
        if go is not None:
            cid = r.cmds.go(sysid, go.task, go.x_m, go.y_m, go.radius_m)
        if go is None:                               # before the start: nothing to go to
            self._publish(name, order.action_id, "released", now)
        else:
            self._wait(name, order, "released", cid)

    def forget(self):
        """The desk is gone (the allocation lost): drop the outcomes still awaited, so that
        a restarted desk, whose action ids start again, is never answered for an old order."""
        for waits in self._waits.values():
            waits.clear()

    def _wait(self, name, order, want, cid):
        self._waits[name].append(_Wait(order.action_id, want, cid))

    def _publish(self, name, action_id, outcome, now):
        self._out[name].put(OperatorOutcome(action_id, float(now), name, outcome))

    def on_event(self, ev):
        """A CommandEvent of the bridge's command manager."""
        name = self._names.get(ev.boat)
        waits = self._waits.get(name)
        if not waits:
            return
        for w in list(waits):
            outcome = None
            if w.want == "confirmed" and (ev.kind == "estop_confirmed" or (
                    ev.kind == "acked" and ev.command_kind == "estop"
                    and ev.result == MAV_RESULT_ACCEPTED)):
                outcome = "confirmed"
            elif w.want == "confirmed" and ev.kind == "failed" and ev.command_kind == "estop":
                outcome = "failed"
            elif w.cid is not None and ev.command_id == w.cid:
                if ev.kind == "acked":
                    outcome = w.want if ev.result == MAV_RESULT_ACCEPTED else "denied"
                elif ev.kind == "superseded" and w.want == "released" and self._newer_go(ev.boat):
                    w.cid = self._newer_go(ev.boat)    # the allocation took it on: follow that go
                elif ev.kind in ("failed", "superseded", "cancelled"):
                    outcome = ev.kind
            if outcome is not None:
                waits.remove(w)
                self._publish(name, w.action_id, outcome, ev.t_s)

    def _newer_go(self, sysid):
        gos = [c.command_id for c in self.radio.cmds.pending(sysid) if c.kind == "go"]
        return gos[-1] if gos else None
