"""Onboard switching at the station: broadcast X, relay poses, count the boats' own switches.

Under a mission's ``switching: onboard`` the daemon draws no switches. The
boats draw them (onboard/flotboat/switching.py, the firmware's
fb_switching.cpp) from the same per-robot rates the allocator uses
(docs/model.md; the gains and beta go out as float32). This module sits in the
allocation (in the allocator's place) and talks to the radio bridges over the
bus (:mod:`.components.onboard_relay` is their side), so it works the same in
one process and with the components as processes:

* publishes the switching configuration (task centres, circle radius, the
  seed of the boats' generators, the edge table:
  :class:`~drivers.bus.messages.SwitchingSetup` on ``switching/setup``) every
  ``switching.setup_period_s``, from the first step, and every radio bridge
  broadcasts it (drivers/mavlink/switching.py), so a boat that boots late or
  misses a copy gets it;
* once the mission starts, publishes the live counts X
  (:class:`~drivers.bus.messages.SwitchingCounts` on ``switching/counts``, sent
  on as FLOTILLA_COUNTS) at once on every change, with the epoch + 1, and again
  every ``1 / switching.counts_rate_hz`` s; with the "enabled" flag while the
  mission runs, without it after the end;
* counts the switches from the boats' FLOTILLA_SWITCH reports (passed on by
  their radio bridge as :class:`~drivers.bus.messages.SwitchReport`) by their
  per-boat counter (a lost report is counted when the next arrives; a
  repeat is ignored), records each on ``/daemon/switch`` and tells the fleet
  (``Fleet.command_sent``), so X follows at once (a switch reported after the
  end, drawn before the boat heard it, moves the fleet but is not counted:
  ``/daemon/switch_late``); a boat whose telemetry
  names another task than the fleet's (every report of a switch lost) is
  re-placed from it (``/daemon/onboard_resync``).

The seed comes from the daemon's seeded generator, so a HIL run replays.
This is the object the allocation holds as its allocator: :meth:`advance`
yields no decisions.
"""

import math

from drivers.bus import keys as K
from drivers.bus.messages import SwitchEdge, SwitchingCounts, SwitchingSetup, SwitchReport
from drivers.mavlink import switching as SW

from ..model.rates import EdgeRates

class OnboardSwitching:
    """See the module docstring. ``daemon``: the
    :class:`~ground_station.daemon.components.allocation.AllocationComponent` (mission,
    fleet, record, clock, switches, started_s, finished_s, pending(boat)); ``bus`` its bus."""

    def __init__(self, daemon, bus, rng, transit_aware=False):
        mission = daemon.mission
        if mission.beta_auto:
            from ..model.beta_design import design_beta

            beta = design_beta(mission).beta
        else:
            beta = mission.beta
        self.daemon = daemon
        self.settings = mission.switching
        self.transit_aware = bool(transit_aware)
        self.table = SW.edge_table(mission.K, beta, mission.edges)
        self.edge_rates = EdgeRates(mission.K, beta, mission.edges)   # the boats' rates, as the allocator's
        positions = [t.position_m for t in mission.tasks]
        self.seed = int(rng.integers(1, 2**32))
        self.config = SW.config_id(positions, mission.circle_radius_m, self.seed, self.table)
        SW.setup_messages(positions, mission.circle_radius_m, False, self.seed, self.table,
                          self.config)                 # what the radios will build: refused here
        self.setup = SwitchingSetup(self.config, self.seed, False, float(mission.circle_radius_m),
                                    tuple((float(x), float(y)) for x, y in positions),
                                    tuple(SwitchEdge(*e) for e in self.table))
        site = bus.site
        self._setup_pub = bus.publisher(K.switching_setup(site))
        self._counts_pub = bus.publisher(K.switching_counts(site))
        self._reports = bus.subscriber(K.switch_all(site))
        self.setup_period_s = float(self.settings["setup_period_s"])
        self.counts_period_s = 1.0 / float(self.settings["counts_rate_hz"])
        self.next_setup_s = -math.inf
        self.next_counts_s = math.inf     # no counts before the start
        self.active = False               # between the start and the end
        self.enabled = False              # the ENABLED flag: active and not paused
        self.epoch = 0
        self._sent = None                 # counts of the last epoch
        self._counter = {}                # boat name -> its last switch counter seen
        self.stats = {"setup_sent": 0, "counts_sent": 0, "reports": 0, "repeats": 0,
                      "lost_reports": 0, "resyncs": 0, "late": 0}

    # --- what the daemon calls --------------------------------------------------
    def advance(self, t_s):
        """The allocator's interface: the station draws no switches."""
        return []

    def start(self, now):
        self.active = self.enabled = True
        self.next_counts_s = now

    def finish(self, now):
        self.active = self.enabled = False
        self._broadcast_counts(self.daemon.fleet.counts())

    def pause(self, now):
        """Operator pause: counts go on (every boat hears it within one repeat), ENABLED clear."""
        if self.active and self.enabled:
            self.enabled = False
            self._broadcast_counts(self.daemon.fleet.counts())

    def resume(self, now):
        if self.active and not self.enabled:
            self.enabled = True
            self._broadcast_counts(self.daemon.fleet.counts())

    def tick(self, now):
        if now >= self.next_setup_s:
            self._setup_pub.put(self.setup)
            self.stats["setup_sent"] += 1
            self.next_setup_s = now + self.setup_period_s
        if not self.active:
            return
        counts = self.daemon.fleet.counts()
        if self._sent is None or not (counts == self._sent).all():
            self.epoch = (self.epoch + 1) % SW.EPOCH_MOD
            self._sent = counts.copy()
            self._broadcast_counts(counts)
            self.next_counts_s = now + self.counts_period_s
        elif now >= self.next_counts_s:
            self._broadcast_counts(counts)
            self.next_counts_s += self.counts_period_s
            if self.next_counts_s <= now:
                self.next_counts_s = now + self.counts_period_s

    def _broadcast_counts(self, counts):
        self._counts_pub.put(SwitchingCounts(float(self.daemon.clock.monotonic()), self.epoch,
                                             self.config, self.enabled, self.transit_aware,
                                             tuple(int(c) for c in counts)))
        self.stats["counts_sent"] += 1

    def take_reports(self, now):
        """The boats' switch reports the radio bridges passed on since the last call."""
        for key, msg in self._reports.drain():
            name = K.boat_of(key)
            if type(msg) is SwitchReport and name in self.daemon.switches:
                self.on_report(name, msg, now)

    def on_telemetry(self, name, task, now):
        """A boat's telemetry names its task (-1: none): one that disagrees is re-placed."""
        d = self.daemon
        if d.started_s is None:
            return
        if 0 <= task < d.mission.n_tasks and not d.pending(name) \
                and d.fleet.commanded(name) not in (None, task):
            self.stats["resyncs"] += 1
            d.record.add("/daemon/onboard_resync", d.clock.now_us, boat=name,
                         was=d.fleet.commanded(name), task=int(task))
            d.fleet.command_sent(name, task, now)

    def on_report(self, name, r, now):
        """One SwitchReport of boat ``name``: counted by the increase of its counter."""
        d = self.daemon
        if d.started_s is None:
            return
        n = r.switches
        last = self._counter.get(name, 0)
        delta = (n - last) % 65536
        if delta == 0:
            self.stats["repeats"] += 1
            return
        if delta >= 32768:            # the boat restarted: its counter began again
            delta = n
        self._counter[name] = n
        self.stats["reports"] += 1
        self.stats["lost_reports"] += delta - 1
        src, dst = int(r.src), int(r.dst)
        late = d.finished_s is not None      # drawn before the boat heard the end: not the mission's
        if late:
            self.stats["late"] += delta
        else:
            d.switches[name] += delta
        d.record.add("/daemon/switch_late" if late else "/daemon/switch", d.clock.now_us, boat=name,
                     src=src, dst=dst, source="onboard", epoch=int(r.epoch), counted=int(delta),
                     boat_ms=int(r.time_boot_ms))
        if dst < d.mission.n_tasks:
            d.fleet.command_sent(name, dst, now)
