"""What both HIL worlds (lockstep and wall-clock) record, and the station and boat
faults both carry out: one copy, mixed into :class:`~hil_tests.world.LockstepWorld`
and :class:`~hil_tests.wallclock.WallClockWorld`.

The world provides ``record``, ``boats``, ``faults``, ``station``, ``physics``,
``_active`` (indices of faults in force), ``_states`` (boat -> last recorded state), ``_last_pulse`` (boat -> last recorded
pulse pair), ``agents``, ``powered`` and ``_fresh_agent(i, t_us)`` (a started agent
for boat ``i`` booting at ``t_us``: a boat switched back on).
"""

from .agents.base import pulses_equal

SUPPRESS = {"heartbeat_off": "heartbeat", "poses_off": "poses"}


class WorldBookkeeping:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()

    def _boat_power(self, i, on, t_us):
        """Switch boat ``i`` off (its code stops, its pins carry nothing) or on (a new boot)."""
        if on:
            self.agents[i] = self._fresh_agent(i, t_us)
        else:
            self.agents[i].close()
        self.powered[i] = on

    def _faults(self, t_us):
        """Start and end the station and boat faults of the script at ``t_us``."""
        t = t_us / 1e6
        for f in self.faults:
            if f.subsystem not in ("station", "boat"):
                continue
            on = f.active(t)
            if on == (f.index in self._active):
                continue
            (self._active.add if on else self._active.discard)(f.index)
            self.record.add("/events", t_us, kind=f.kind + ("_start" if on else "_end"), **f.params)
            if f.kind in SUPPRESS:
                self.station.suppress[SUPPRESS[f.kind]] = on
            elif f.kind == "boat_off":
                self._boat_power([b.name for b in self.boats].index(f.params["boat"]), not on, t_us)

    def _boat_state(self, i, t_us, out):
        """Record a boat's state and failsafe bits when its runtime reports a change."""
        st = (out.state, out.failsafe)
        if st != self._states.get(i) and out.state is not None:
            self._states[i] = st
            self.record.add("/boat/state", t_us, boat=self.boats[i].system_id, state=out.state,
                            failsafe=out.failsafe)

    def _motors(self, t_us, rows, outs, live):
        """Record each boat's pulse pair when it changes (NaN: no pulse, recorded as null).

        ``rows``: each boat's (left, right) pulse pair, us; ``outs``: the Observations of
        the boats ``live`` (their commands go with a change)."""
        last = self._last_pulse
        perm = None
        for i, new in enumerate(rows):
            old = last.get(i)
            # tuple == is all-equal (a NaN only equal to itself): then pulses_equal is True
            if old is not None and (old == new or pulses_equal(old, new)):
                continue
            last[i] = new = (float(new[0]), float(new[1]))
            if perm is None:
                perm = dict(zip(live, outs))
            o = perm.get(i)
            lp, rp = (o.left, o.right) if o is not None else (0, 0)
            self.record.add("/boat/motors", t_us, boat=self.boats[i].system_id,
                            left_us=new[0], right_us=new[1], left_permille=int(lp),
                            right_permille=int(rp))

    def _truth(self, t_us):
        """The physics' state of every boat on ``/truth/pose``."""
        eta = self.physics.hulls.eta.tolist()   # floats, as float(eta[i, k])
        nu = self.physics.hulls.nu.tolist()
        for i, b in enumerate(self.boats):
            self.record.add("/truth/pose", t_us, boat=b.system_id, x_m=eta[i][0],
                            y_m=eta[i][1], yaw_rad=eta[i][2], u_mps=nu[i][0],
                            v_mps=nu[i][1], r_radps=nu[i][2])
