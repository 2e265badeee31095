"""The wall-clock world: the HIL on real time with the real transports.

Where :class:`hil_tests.world.LockstepWorld` hands frames and bytes over in
memory on one simulated clock, this world runs the deployed process
topology on ``time.monotonic``:

* the virtual mocap's frames go out as NatNet 4.1 over UDP on 127.0.0.1
  (:class:`hil_tests.mocap_natnet.NatNetPublisher`, unicast or multicast as
  the mission's ``mocap`` section says) and the station reads them with the
  real client (``open_mocap("natnet", ...)``);
* every XBee (the station's and one per boat) is a
  :class:`drivers.xbee.virtual_module.VirtualXBeeModule` on its own pty; the
  station opens ITS module's slave path with ``serial.Serial`` as it would
  open ``/dev/ttyUSB0``, and each boat's UART is the boat side of its
  module's pty, opened the same way by this world;
* the boat code runs as agents (:mod:`hil_tests.agents`) stepped every
  ``step_ms`` (10 ms) of wall time with the bytes that arrived on its pty;
  for the firmware kind, flotsim's own UART pty is the boat's UART and this
  world pumps bytes between it and the boat's module pty each step.

One step k (nominal time ``t = k * dt`` on the clock that started at
``origin_s``): boat ptys read -> agents step ``dt`` -> replies written to
the ptys -> physics ``dt`` -> ``mocap.advance(t + dt)`` (the publisher
thread sends each frame when its delivery time comes on the wall clock) ->
station step (its own clock is the wall clock: :class:`WallClock`). Steps
are paced to absolute deadlines ``origin_s + k * dt``: a late step is
followed by the next at once until the loop has caught up, so lateness
never accumulates into drift; steps that started more than one step late
are counted (``overruns``) with the worst lateness (``max_lag_s``).

Not a lockstep run: threads and the kernel decide when bytes and datagrams
move, so a seed does not replay to the bit. The radio medium is the instant
:class:`drivers.xbee.virtual.VirtualAir` (no 802.15.4 timing, loss,
collisions or air faults): an ``air`` fault is refused with one line.
docs/hil_wallclock.md has the topology and what is real.
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np

from .bookkeeping import WorldBookkeeping
from .faults import Fault
from .record import Record
from .world import BOOT_SPREAD_S, STATION64, HilError, build_physics, fleet, start_poses

LOOPBACK = "127.0.0.1"
SERIAL_READ_MAX = 1 << 16        # bytes taken from one pty in one step at most


class WallClock:
    """Seconds and microseconds since ``origin_s`` on ``time.monotonic``
    (the station's clock in wall-clock mode; ``SimClock``'s interface)."""

    def __init__(self, origin_s=None, clock=time.monotonic):
        self._clock = clock
        self.origin_s = clock() if origin_s is None else float(origin_s)

    def restart(self, origin_s=None):
        self.origin_s = self._clock() if origin_s is None else float(origin_s)
        return self.origin_s

    def monotonic(self):
        """Seconds since the origin."""
        return self._clock() - self.origin_s

    time = monotonic

    @property
    def now_us(self):
        """Whole microseconds since the origin."""
        return int(round(self.monotonic() * 1e6))

    def __repr__(self):
        return f"WallClock({self.monotonic():.6f} s)"


class Pacer:
    """Step k is due at ``origin_s + k * step_s`` (absolute: no drift). ``wait(k)``
    sleeps until then, or, when late, returns at once and books the lateness;
    a step that starts more than one step late is an overrun."""

    def __init__(self, step_s, origin_s, now=time.monotonic, sleep=time.sleep):
        if not step_s > 0:
            raise ValueError(f"Pacer: step_s {step_s!r} must be > 0 seconds")
        self.step_s, self.origin_s = float(step_s), float(origin_s)
        self._now, self._sleep = now, sleep
        self.overruns = 0
        self.max_lag_s = 0.0

    def wait(self, k):
        """Seconds step ``k`` starts late (0.0 when on time)."""
        deadline = self.origin_s + k * self.step_s
        now = self._now()
        if now < deadline:
            self._sleep(deadline - now)
            return 0.0
        lag = now - deadline
        self.max_lag_s = max(self.max_lag_s, lag)
        if lag > self.step_s:
            self.overruns += 1
        return lag


class _SentLog:
    """The virtual mocap as the publisher sees it, keeping (frame, stamp, poses)
    of every frame handed to the NatNet server (read by tests and the summary)."""

    def __init__(self, mocap):
        self._mocap = mocap
        self.sent = []
        self.muted_until_s = 0.0        # time.monotonic(): frames due before then are never sent

    def take_due(self, now_s=None):
        frames = self._mocap.take_due(now_s)
        if time.monotonic() < self.muted_until_s:
            return []
        self.sent.extend(frames)        # list.extend: one step, safe across threads
        return frames

    def __getattr__(self, name):
        return getattr(self._mocap, name)


class WallClockWorld(WorldBookkeeping):
    """A mission on the wall clock; see the module docstring.

    ``mission``, ``seed``, ``agents``, ``faults`` (mocap, station and boat
    kinds), ``script``, ``record``, ``ready_timeout_s``, ``truth_every``,
    ``signing_key`` as :class:`~hil_tests.world.LockstepWorld`;
    ``free_ports=True`` binds the NatNet server to free UDP ports chosen now
    instead of the mission's ``command_port`` / ``data_port`` (tests);
    ``transport`` overrides the mission's ``mocap.transport``;
    ``external_station=True`` runs no station here: the station's pty
    (``station_module.port``) and the NatNet server (``publisher.command_port``)
    wait for another process, the daemon, to open them (station and boat
    faults need the scripted station and are refused); ``station_link``: a
    path made a symlink to the station's pty, the name a mission gives as
    ``radio.port`` when the pty is replaced (:meth:`unplug_station`,
    :meth:`replug_station`: a USB adapter pulled out and plugged back).
    """

    def __init__(self, mission, seed=0, agents=None, faults=(), script=(), record=None,
                 ready_timeout_s=5.0, truth_every=10, signing_key=None, free_ports=False,
                 transport=None, connect_timeout_s=2.0, external_station=False, station_link=None):
        self.station_link = None if station_link is None else str(station_link)
        self._cleanup = []
        self._closed = False
        try:
            self._build(mission, seed, agents, faults, script, record, ready_timeout_s,
                        truth_every, signing_key, free_ports, transport, connect_timeout_s,
                        external_station)
        except BaseException:
            self.shutdown()
            raise

    def _build(self, mission, seed, agents, faults, script, record, ready_timeout_s,
               truth_every, signing_key, free_ports, transport, connect_timeout_s,
               external_station):
        import serial
        from ground_station.mission.simulation import AGENT_KINDS

        from drivers.mocap import open_mocap
        from drivers.xbee.virtual import VirtualAir
        from drivers.xbee.virtual_module import VirtualXBeeModule

        from .agents import make_agent, step_many
        from .mocap import VirtualMocap
        from .mocap_natnet import NatNetPublisher
        from .station import ScriptedStation

        sim = mission.simulation
        if sim.get("site_problem"):
            raise HilError(f"{mission.source}: simulation.site_size_m: {sim['site_problem']}")
        self.mission, self.seed = mission, int(seed)
        seqs = np.random.SeedSequence(self.seed).spawn(5)
        self.rng = {name: np.random.default_rng(s)
                    for name, s in zip(("mocap", "air", "physics", "keys", "start"), seqs)}
        self.record = record if record is not None else Record()
        self.step_us = int(sim.get("step_ms", 10)) * 1000
        self.dt_s = self.step_us / 1e6
        self.truth_every = int(truth_every)
        self.boats = fleet(mission)
        n = len(self.boats)
        self.faults = sorted(faults, key=lambda f: (f.at_s, f.index))
        for f in self.faults:
            if not isinstance(f, Fault):
                raise HilError(f"faults: {f!r} is not a parsed Fault (use hil_tests.faults)")
            if f.subsystem == "air":
                raise HilError(f"faults: {f.kind!r} at {f.at_s:g} s needs the lockstep air; the "
                               "wall-clock mode's pty modules share an instant VirtualAir")
        self._step_many = step_many
        self.key = None
        if mission.radio.get("signing"):
            self.key = signing_key or bytes(self.rng["keys"].integers(0, 256, 32, dtype=np.uint8))

        hulls = [dict(sim.get("hull", {}), **sim.get("boats", {}).get(b.name, {}).get("hull", {}))
                 for b in self.boats]
        self.physics = build_physics(mission, n, hulls, self.rng["physics"], dt_s=self.dt_s)
        for i, pose in enumerate(start_poses(mission, self.boats, self.rng["start"])):
            self.physics.place(i, *pose)
        self._warm_physics(mission, hulls)

        # motion capture: virtual frames -> NatNet over UDP loopback -> the real client
        mc, mcs = mission.mocap, sim.get("mocap", {})
        self.mocap = VirtualMocap([b.rigid_body_id for b in self.boats], self.rng["mocap"],
                                  rate_hz=mc["rate_hz"],
                                  faults=[f for f in self.faults if f.subsystem == "mocap"],
                                  noise_position_m=mcs.get("position_noise_m", 0.0003),
                                  noise_yaw_rad=mcs.get("yaw_noise_rad", 0.002),
                                  latency_s=mcs.get("latency_s", 0.005),
                                  undefined=tuple(b.rigid_body_id for b in self.boats
                                                  if sim.get("boats", {}).get(b.name, {}).get("mocap")
                                                  == "undefined"))
        self.mocap.advance(0.0, self.physics.hulls.eta)
        self.transport = transport or mc.get("transport", "multicast")
        self.mocap_log = _SentLog(self.mocap)
        ports = ({"command_port": 0, "data_port": None} if free_ports else
                 {"command_port": int(mc["command_port"]), "data_port": int(mc["data_port"])})
        try:
            self.publisher = NatNetPublisher(self.mocap_log, version="4.1", transport=self.transport,
                                             server=LOOPBACK, multicast_group=mc["multicast_group"],
                                             up_axis=mc.get("up_axis", "y"), **ports)
        except OSError as err:
            raise HilError(f"virtual NatNet server: cannot bind {LOOPBACK} ports {ports}: "
                           f"{err.strerror} (another Motive or HIL run? try free ports)") from None
        self._cleanup.append(self.publisher.stop)
        self.publisher.start()
        self.external_station = bool(external_station)
        if not external_station and len(mission.radio_list) > 1:
            raise HilError(f"{mission.source}: the scripted station drives one radio; a mission "
                           f"with {len(mission.radio_list)} radios needs external_station=True "
                           "(the daemon)")
        if self.external_station and script:
            raise HilError("script commands are sent by the scripted station; with "
                           "external_station=True the daemon sends the commands")
        if self.external_station and any(f.subsystem == "station" for f in self.faults):
            raise HilError("faults: heartbeat_off / poses_off act on the scripted station; with "
                           "external_station=True the daemon is the station")
        self.mocap_source = None if self.external_station else open_mocap("natnet", server=LOOPBACK,
                                       command_port=self.publisher.command_port,
                                       data_port=self.publisher.data_port, transport=self.transport,
                                       multicast_group=mc["multicast_group"],
                                       up_axis=mc.get("up_axis", "y"),
                                       connect_timeout_s=connect_timeout_s)
        if self.mocap_source is not None:
            self._cleanup.append(self.mocap_source.close)
            self.mocap_source.connect()

        # radios: one pty module per node on one instant air
        radio = mission.radio
        radios = mission.radio_list
        # one instant air per 802.15.4 channel: modules on different channels never hear
        # each other (a mission's radios each have their own, docs/daemon.md "Several radios")
        self.airs = {}
        self.air = self._air_of(radio["channel"])
        sr = sim.get("station_radio", {})
        self._station_args = (VirtualXBeeModule, sr.get("address", radio.get("address") or STATION64),
                              radio, sr, radio["api_mode"])
        self.station_module = self._module(*self._station_args)
        # radios 1, 2, ... of a radios list: a module each, on its own channel and pty
        self.station_modules = [self.station_module] + [
            self._module(VirtualXBeeModule, r.get("address") or STATION64 + k, r, {}, r["api_mode"])
            for k, r in enumerate(radios) if k > 0]
        if self.station_link is not None:
            self._link_station()
            self._cleanup.append(lambda: os.path.lexists(self.station_link)
                                 and os.unlink(self.station_link))
        self.modules, self.kinds = [], []
        for b in self.boats:
            bs = sim.get("boats", {}).get(b.name, {})
            kind = bs.get("agents", agents or sim.get("agents", "host"))
            if kind not in AGENT_KINDS:
                raise HilError(f"agents: {kind!r} is not one of {', '.join(AGENT_KINDS)}")
            self.kinds.append(kind)
            real = bs.get("radio", {})
            self.modules.append(self._module(VirtualXBeeModule, real.get("address", b.xbee_address),
                                             radios[getattr(b, "radio", 0)], real, 2,
                                             node_id=b.name))
        # each host opens its module's slave path as it would open /dev/ttyUSB0
        self.station_serial = (None if self.external_station else
                               self._open(serial, self.station_module.port, radio["baud"]))
        self.boat_serials = [self._open(serial, m.port, radio["baud"]) for m in self.modules]

        self.agents = []
        self._make_agent = make_agent
        for b, kind in zip(self.boats, self.kinds):
            agent = self._new_agent(kind, b)
            self.agents.append(agent)
            info = agent.start()
            self.record.add("/events", 0, kind="boat_boot", boat=b.name,
                            runtime=str(info.get("runtime")), pty=str(info.get("pty")))
        self.boot_us = [int(self.rng["start"].uniform(0.0, BOOT_SPREAD_S) * 1e6) // self.step_us
                        * self.step_us for _ in range(n)]
        self.powered = [True] * n
        self._last_pulse, self._states, self._active = {}, {}, set()

        self.clock = WallClock()
        self.station = None
        if not self.external_station:
            self.station = ScriptedStation(mission, self.station_serial, self.mocap_source,
                                           self.clock, self.record, key=self.key, script=script,
                                           ready_timeout_s=ready_timeout_s, module=radio["module"])
        self._k = 0
        self.pacer = None
        self.busy_s = 0.0
        self.wall_s = 0.0
        self._started = False

    def _warm_physics(self, mission, hulls):
        """Step a throwaway copy once so the compiled kernels load now, not in step 0
        (half a second on a first run); its own generator, the world's draws untouched."""
        spare = build_physics(mission, len(hulls), hulls, np.random.default_rng(0), dt_s=self.dt_s)
        pulses = np.full((len(hulls), 2), 1500.0)
        pulses[0] = np.nan
        spare.step(self.dt_s, 0.0, pulses)

    def _air_of(self, channel):
        from drivers.xbee.virtual import VirtualAir

        if channel not in self.airs:
            self.airs[channel] = VirtualAir()
        return self.airs[channel]

    def _module(self, cls, address, radio, over, api_default, node_id="FLOTILLA"):
        channel = over.get("channel", radio.get("channel", 0x0C))
        m = cls(address, module=radio["module"], api_mode=over.get("api_mode", api_default),
                baud=over.get("baud", radio["baud"]), my16=over.get("my16", 0xFFFE),
                channel=channel, pan_id=over.get("pan_id", 0x3332),
                node_id=node_id, air=self._air_of(channel))
        self._cleanup.append(m.close)
        return m

    def _open(self, serial, port, baud):
        ser = serial.Serial(port, baud, timeout=0, write_timeout=1.0)
        self._cleanup.append(ser.close)
        return ser

    def mute_mocap(self, seconds):
        """Motive stops streaming for ``seconds`` of wall time from now: the frames made
        meanwhile are never sent (its command port still answers)."""
        self.mocap_log.muted_until_s = time.monotonic() + float(seconds)

    def unplug_station(self):
        """The station's USB radio pulled out: its module and pty close (the host's
        reads fail, as on a hung-up tty) and ``station_link`` vanishes."""
        self.station_module.close()
        if self.station_link is not None:
            os.unlink(self.station_link)

    def replug_station(self, **settings):
        """Plugged back: a fresh module (same address and settings) on a new pty, named
        again by ``station_link``. For an external station (it opens the link itself).
        ``settings`` (``channel``, ``pan_id``, ``api_mode``, ``baud``, as in
        ``simulation.station_radio``) make it come back otherwise, as a module
        reconfigured or swapped for a spare while it was away."""
        cls, address, radio, over, api = self._station_args
        self.station_module = self._module(cls, address, radio, {**over, **settings}, api)
        if self.station_link is not None:
            self._link_station()

    def _link_station(self):
        tmp = self.station_link + ".new"
        os.symlink(self.station_module.port, tmp)
        os.replace(tmp, self.station_link)

    def _new_agent(self, kind, boat):
        # the firmware's UART is flotsim's own pty (opened with pyserial by its runner)
        opts = {"uart": "pty"} if kind == "firmware" else {}
        agent = self._make_agent(kind, system_id=boat.system_id, key=self.key, **opts)
        self._cleanup.append(agent.close)
        return agent

    # --- contract -----------------------------------------------------------
    def time(self):
        """Nominal seconds of the steps run (the physics' and the boats' clock)."""
        return self._k * self.dt_s

    def start(self):
        """Wall time zero is now (for the mocap's delivery and the station's clock)."""
        self.clock.restart(self.publisher.restart_clock())
        self.pacer = Pacer(self.dt_s, self.clock.origin_s)
        self._started = True
        # the built world, the boat code and every module loaded go to the collector's
        # permanent generation: a full collection scans only what the run makes since. A
        # 30 s tank run otherwise met one of 91 ms near 28 s (measured by bench/
        # daemon_latency.py), in which the virtual Motive sent no frame and the module read
        # nothing: no real tank stops its mocap for that
        gc.freeze()

    def step(self):
        """Step k at nominal t = k * dt; does not wait (``run`` paces)."""
        if not self._started:
            self.start()
        t_us = self._k * self.step_us
        t1 = t_us + self.step_us
        self._faults(t_us)
        live = [i for i in range(len(self.agents)) if self.powered[i] and t_us >= self.boot_us[i]]
        rxs = [self._read_boat(i) for i in live]
        outs = self._step_many([self.agents[i] for i in live], self.step_us // 1000, rxs) if live else []
        pulses = np.full((len(self.agents), 2), np.nan)
        for i, rx, out in zip(live, rxs, outs):
            if rx:
                self.record.add("/uart", t_us, node=self.boats[i].name, direction="host_rx", data=rx)
            if out.tx:
                self.boat_serials[i].write(out.tx)
                self.record.add("/uart", t1, node=self.boats[i].name, direction="host_tx", data=out.tx)
            pulses[i] = out.pulse_us
            self._boat_state(i, t1, out)
        self._motors(t1, pulses.tolist(), outs, live)
        self.physics.step(self.dt_s, t_us / 1e6, pulses)
        self.mocap.advance(t1 / 1e6, self.physics.hulls.eta)
        self._k += 1
        if self.station is not None:
            self.station.step()
        if self._k % self.truth_every == 0:
            self._truth(t1)

    def run(self, duration_s, progress=None, stop=None):
        """Run until nominal ``duration_s``, each step at its wall-clock deadline; ``stop``:
        a callable, the run ends early at the first step it is true before (a test's
        ``threading.Event().is_set``, with the world stepping in its own thread)."""
        if not self._started:
            self.start()
        end_k = int(round(duration_s / self.dt_s))
        while self._k < end_k and not (stop is not None and stop()):
            self.pacer.wait(self._k)
            t0 = time.monotonic()
            self.step()
            self.busy_s += time.monotonic() - t0
            if progress is not None and self._k % 100 == 0:
                progress(self.time())
        self.wall_s = self.clock.monotonic()
        return self.record

    def pacing(self):
        """How the loop kept time: steps, overruns, worst lateness, busy fraction."""
        wall = self.wall_s if self.wall_s else (self.clock.monotonic() if self._started else 0.0)
        pacer = getattr(self, "pacer", None)
        return {"steps": self._k, "step_s": self.dt_s, "overruns": pacer.overruns if pacer else 0,
                "max_lag_s": round(pacer.max_lag_s, 6) if pacer else 0.0, "wall_s": round(wall, 3),
                "busy_fraction": round(self.busy_s / wall, 3) if wall else None,
                "frames_sent": self.publisher.frames_sent,
                "frames_received": (self.mocap_source.stats.get("frames", 0)
                                    if self.mocap_source is not None else None)}

    def shutdown(self):
        """Close everything opened, last first (idempotent; never raises)."""
        if self._closed:
            return
        self._closed = True
        if getattr(self, "_started", False):      # a world that failed to build did not
            gc.unfreeze()
        while self._cleanup:
            close = self._cleanup.pop()
            try:
                close()
            except Exception:   # noqa: BLE001 - close every resource whatever one does
                pass

    # --- internals ----------------------------------------------------------
    def _read_boat(self, i):
        ser = self.boat_serials[i]
        n = ser.in_waiting
        return ser.read(min(n, SERIAL_READ_MAX)) if n else b""

    def _fresh_agent(self, i, t_us):
        agent = self._new_agent(self.kinds[i], self.boats[i])
        agent.start()
        return agent


class WallClockResult:
    """What ``run_wall_clock`` returns: the world, its record, the wall seconds taken."""

    def __init__(self, world, wall_s):
        self.world, self.record, self.wall_s = world, world.record, wall_s

    @property
    def digest(self):
        return self.record.digest()

    def summary(self):
        from .run import world_summary

        w = self.world
        out = world_summary(w, self.wall_s)
        out["mode"] = "wall-clock"
        out["station"]["ready"] = w.station.ready
        out.update({
            "ptys": {"station": w.station_module.port,
                     **{b.name: m.port for b, m in zip(w.boats, w.modules)}},
            "natnet": {"transport": w.transport, "command_port": w.publisher.command_port,
                       "data_port": w.publisher.data_port},
            "pacing": w.pacing(),
            "air": {"packets": w.air.sent, "lost": w.air.lost},
        })
        return out


def run_wall_clock(mission, script=None, seed=0, agents=None, duration_s=None, out=None,
                   progress=None, truth_every=10, ready_timeout_s=5.0, free_ports=False):
    """``hil_tests.run.run_mission`` on the wall clock (``python -m hil_tests ... --wall-clock``)."""
    from ground_station.mission.loader import load_mission

    from .run import load_script

    if not hasattr(mission, "tasks"):
        mission = load_mission(mission)
    faults, commands = load_script(mission, script)
    world = WallClockWorld(mission, seed=seed, agents=agents, faults=faults, script=commands,
                           truth_every=truth_every, ready_timeout_s=ready_timeout_s,
                           free_ports=free_ports)
    try:
        world.run(mission.duration_s if duration_s is None else duration_s, progress)
    finally:
        world.shutdown()
    result = WallClockResult(world, world.wall_s)
    if out:
        world.record.write_mcap(out, metadata={"mission": mission.source, "seed": seed,
                                               "agents": ",".join(world.kinds), "mode": "wall-clock"})
    return result
