"""What the daemon records beside its decisions: rates, link statistics, the radio's .tlog.

:class:`DaemonRecording` is ticked at the end of every daemon pass
(:meth:`DaemonStation.tick`) and adds to the run's record:

* ``/daemon/rates`` when the allocator's rates change (X or eligibility
  changed, or a decision; not under onboard switching, where each boat draws
  its own from the X the station broadcasts): ``rates_per_s`` (one per directed transition, as
  the scheduler uses them: 1/s), ``src`` and ``dst`` (0-based task indices of
  each transition), ``total_per_s``;
* ``/daemon/link_stats`` every ``link_period_s`` (1 s), one per radio (``radio``:
  its index, 0 for the mission's one radio): the radio's totals since
  the start, ``bytes_in`` / ``bytes_out`` (serial bytes), ``frames_in`` /
  ``frames_out`` (XBee API frames), ``tx_failures`` (TX status reports other
  than success), ``no_ack`` per boat, the MAVLink counters (``mav_frames_in``,
  ``mav_bad_crc``, ``mav_bad_signature``, ``mav_dropped``), ``mocap_frames``;
  and over the last period ``period_s``, ``bytes_in_per_s``,
  ``bytes_out_per_s``, ``mocap_hz`` (frames per second);

``/daemon/clock`` once at the first pass: ``unix_s``, the Unix time (the
clock of the ``.tlog`` and of MAVLink signing) at that record time; and it
gives the streaming record (:meth:`Record.poll`) and the ``.tlog``
writers (:mod:`ground_station.daemon.tlog`, one per radio, each hooked into its
bridge as its ``mav_tap``) their turn to flush, on the daemon's clock.
"""

from __future__ import annotations

import numpy as np

from .radio_bridge import PutOff
from .tlog import TlogWriter

LINK_PERIOD_S = 1.0


class DaemonRecording:
    def __init__(self, station, tlog_path=None, link_period_s=LINK_PERIOD_S):
        """``tlog_path``: a path (one radio), a list of paths (one per radio) or None."""
        self.st = station
        # the radio bridges (components), radio 0 first
        self.bridges = list(getattr(station, "radios", None) or [getattr(station, "radio", station)])
        self.bridge = self.bridges[0]
        self.link_period_s = float(link_period_s)
        self._next_link_s = None
        self._last = None             # per radio (t_s, bytes_in, bytes_out, mocap_frames) at the last /daemon/link_stats
        self._rates = None
        self.tlogs = []
        if tlog_path is not None:
            paths = list(tlog_path) if isinstance(tlog_path, (list, tuple)) else [tlog_path]
            if len(paths) != len(self.bridges):
                raise ValueError(f"{len(paths)} .tlog path(s) for {len(self.bridges)} radio(s)")
            for bridge, path in zip(self.bridges, paths):
                bridge.mav_tap = TlogWriter(path, bridge.unix_clock)
                self.tlogs.append(bridge.mav_tap)
        self.tlog = self.tlogs[0] if self.tlogs else None
        # a relay's frame may come at any moment: the chunk and the .tlogs flush after it
        self._put_off = PutOff(getattr(station, "relay_soon", lambda: False), station.clock)

    def tick(self, now):
        st = self.st
        a = st.allocator
        if a is not None and hasattr(a, "rates"):     # onboard switching: the boats draw
            rates = a.rates
            if self._rates is None or not np.array_equal(rates, self._rates):
                self._rates = rates
                st.record.add("/daemon/rates", st.clock.now_us, rates_per_s=rates.tolist(),
                              src=list(a.src), dst=list(a.dst), total_per_s=float(rates.sum()))
        if self._next_link_s is None:
            # the record's clock against Unix time (the .tlog's), once
            st.record.add("/daemon/clock", st.clock.now_us, unix_s=self.bridge.unix_clock())
            self._next_link_s = now + self.link_period_s
            self._last = [(now,) + self._totals(b) for b in self.bridges]
        elif now >= self._next_link_s:
            self._link(now)
            self._next_link_s += self.link_period_s
            if self._next_link_s <= now:
                self._next_link_s = now + self.link_period_s
        if self._put_off():
            return
        st.record.poll(st.clock.now_us)
        for t in self.tlogs:
            t.poll()

    @staticmethod
    def _totals(bridge):
        s = bridge.stats
        return s.bytes_in, s.bytes_out, s.mocap_frames

    def _link(self, now):
        st = self.st
        for k, bridge in enumerate(self.bridges):
            s, m = bridge.stats, bridge.mav.stats
            t0, b_in0, b_out0, mocap0 = self._last[k]
            b_in, b_out, mocap = self._totals(bridge)
            dt = now - t0
            st.record.add("/daemon/link_stats", st.clock.now_us, radio=getattr(bridge, "index", k),
                          bytes_in=b_in, bytes_out=b_out,
                          frames_in=s.frames_in, frames_out=s.frames_out,
                          tx_failures=s.tx_status_failed,
                          no_ack={b.name: b.no_ack_reports for b in bridge.boats.values()},
                          mav_frames_in=m.frames_received, mav_bad_crc=m.bad_crc,
                          mav_bad_signature=m.bad_signature, mav_dropped=m.dropped,
                          mav_duplicates=m.duplicates,
                          mocap_frames=mocap, mocap_frames_lost=s.mocap_frames_lost, period_s=dt,
                          bytes_in_per_s=(b_in - b_in0) / dt, bytes_out_per_s=(b_out - b_out0) / dt,
                          mocap_hz=(mocap - mocap0) / dt)
            self._last[k] = (now, b_in, b_out, mocap)

    def close(self):
        for t in self.tlogs:
            t.close()
