"""A radio bridge's side of onboard switching: broadcast what the allocation says, pass on the reports.

Under the mission's ``switching: onboard`` the boats draw their own switches
and the allocation (:class:`~ground_station.daemon.onboard_switching.OnboardSwitching`)
decides what they hear; a radio bridge only relays, both ways:

* in: ``flotilla/<site>/switching/setup`` (:class:`~drivers.bus.messages.SwitchingSetup`)
  and ``switching/counts`` (:class:`~drivers.bus.messages.SwitchingCounts`);
  each one received goes out at once as the MAVLink broadcast it stands for
  (FLOTILLA_SWITCH_TASKS and FLOTILLA_SWITCH_EDGES, FLOTILLA_COUNTS;
  drivers/mavlink/switching.py), to this radio's boats;
* out: every FLOTILLA_SWITCH a boat of this radio sends (copies included: the
  allocation counts by the boat's counter) as a
  :class:`~drivers.bus.messages.SwitchReport` on ``switch/<boat>``; the boats'
  tasks for the allocation's resync travel in their ``telemetry/<boat>`` as
  always.

The gains go over the bus as the float32 values the boats get (doubles on the
bus hold them exactly), so the bytes on the air are the same whichever
process built them.
"""

from __future__ import annotations

from drivers.bus import keys as K
from drivers.bus.messages import SwitchingCounts, SwitchingSetup, SwitchReport
from drivers.mavlink import switching as SW

REPORT = "FLOTILLA_SWITCH"


class OnboardRelay:
    """The onboard switching relay of ``radio`` (a RadioComponent) on ``bus``."""

    def __init__(self, radio, bus):
        self.radio = radio
        site = bus.site
        self._setup = bus.subscriber(K.switching_setup(site))
        self._counts = bus.subscriber(K.switching_counts(site))
        self._reports = {name: bus.publisher(K.switch(site, name)) for name in radio.boats}
        self.stats = {"setup_relayed": 0, "counts_relayed": 0, "reports_passed": 0}
        radio.message_hooks.append(self.on_message)

    def tick(self, now):
        send = self.radio.send
        for _key, msg in self._setup.drain():
            if type(msg) is not SwitchingSetup:
                continue
            table = [tuple(e) for e in msg.edges]
            for m in SW.setup_messages(list(msg.tasks), msg.radius_m, msg.clockwise, msg.seed,
                                       table, msg.config):
                send(0, m)
            self.stats["setup_relayed"] += 1
        for _key, msg in self._counts.drain():
            if type(msg) is not SwitchingCounts:
                continue
            send(0, SW.counts_message(msg.epoch, msg.counts, msg.config, msg.enabled,
                                      msg.settled_only))
            self.stats["counts_relayed"] += 1

    def on_message(self, boat, name, msg, fields, now):
        if name != REPORT:
            return
        self._reports[boat.name].put(SwitchReport(
            float(now), int(fields["time_boot_ms"]), int(fields["switches"]), int(fields["epoch"]),
            int(fields["src"]), int(fields["dst"])))
        self.stats["reports_passed"] += 1
