"""The lockstep world: one simulated clock stepping the tank, the mocap, the air,
the boats' real code and the ground station, in that order, every step.

Crazyswarm2's simulator backend contract: ``time()`` (simulated seconds),
``step()`` (one step), ``shutdown()``. As in ArduPilot SITL's lockstep, the
world moves only when stepped; nothing waits on the wall clock, and the same
seed gives the same :class:`~hil_tests.record.Record` to the bit.

One step of ``dt`` (10 ms by default), from ``t`` to ``t + dt``:

1. the air runs to ``t``; each boat's UART receives what its XBee drove onto
   the line by then;
2. every boat agent runs ``dt`` of its own clock on those bytes (all at once:
   child processes are pipelined) and writes its reply bytes, which enter its
   XBee's UART at ``t + dt``; its motor pins give pulse widths;
3. physics integrates ``dt`` under those pulses (ESCs, hulls, current,
   disturbances, walls, contacts);
4. the clock advances; the virtual mocap samples the new truth and
   delivers the frames due;
5. the ground station runs on the frames and the bytes that reached it.

Seeds: one ``numpy.random.SeedSequence(seed)`` is split into one generator
per subsystem (mocap, air, physics, keys), so adding a fault to one
subsystem never shifts the random draws of another.
"""

from __future__ import annotations

import math
from itertools import chain

import numpy as np

from ground_station.errors import FlotillaError

from .bookkeeping import WorldBookkeeping
from .clock import SimClock
from .faults import Fault
from .record import Record

STATION64 = 0x0013A20040000001
BOOT_SPREAD_S = 1.0             # boats are powered on at seeded times in [0, 1) s
FIO_CLOCK_PPM = 5000.0          # Arduino Fio: 8 MHz ceramic resonator, +-0.5 %
BOARD_CLOCK_PPM = 30.0          # ESP32 / RP2040 boards: quartz crystal, tens of ppm
FIO_UART_BAUD = 58_824          # 57,600 requested at 8 MHz with U2X: UBRR 16 -> 8e6 / (8 * 17)
_DIGI_OUI = 0x0013A200_00000000
_NO_PULSE = (math.nan, math.nan)


class HilError(FlotillaError):
    """The harness cannot run this mission (a site without a size, a component missing)."""

    exit_status = 2


def fleet(mission):
    """The mission's boats; a team given only as N gets boat1..N, ids 1..N, bodies 1..N."""
    if mission.boats:
        return list(mission.boats)
    from ground_station.mission.types import Boat

    return [Boat(f"boat{i}", i, _DIGI_OUI | 0x40A1B200 | i, i) for i in range(1, mission.n_robots + 1)]


def station_names(mission):
    """The air's node name of each coordinator module: ``["station"]`` for one radio,
    else ``["station0", "station1", ...]`` (the names faults and ``/uart`` use)."""
    n = len(mission.radio_list)
    return ["station"] if n == 1 else [f"station{k}" for k in range(n)]


START_SPACING_M = 0.22        # sunflower spacing of boats starting at one task (> 2 hull radii)
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def start_poses(mission, boats, rng):
    """Boats start around the task they are counted at initially, on a sunflower
    pattern (the j-th at radius ``START_SPACING_M * sqrt(j + 0.5)``) so that no two
    hulls overlap however many share a task; headings are seeded."""
    sim = mission.simulation
    if isinstance(sim.get("start"), list):
        return [tuple(p) for p in sim["start"]]
    order = [i for i, c in enumerate(int(c) for c in mission.initial) for _ in range(c)]
    seen = {}
    poses = []
    for k, boat in enumerate(boats):
        yaw = float(rng.uniform(-math.pi, math.pi))
        override = sim.get("boats", {}).get(boat.name, {}).get("start")
        if override:
            poses.append(tuple(override))
            continue
        task = order[k % len(order)] if order else 0
        j = seen[task] = seen.get(task, -1) + 1
        cx, cy = mission.tasks[task].position_m
        r, a = START_SPACING_M * math.sqrt(j + 0.5), j * GOLDEN_ANGLE
        poses.append((cx + r * math.cos(a), cy + r * math.sin(a), yaw))
    return poses


def build_physics(mission, n, hull_overrides, rng, dt_s):
    """:class:`~hil_tests.physics.Physics` from the mission's validated simulation section
    (keys: docs/hil_physics.md); ``hull_overrides``: one dict of HullParams values per boat."""
    from .hull import Hulls
    from .hull_params import NOMINAL, sample
    from .physics import Physics, from_simulation

    sim = mission.simulation
    section = {k: sim[k] for k in ("site_size_m", "walls", "restitution", "current", "disturbance")
               if sim.get(k) is not None}
    base = from_simulation(mission.site, n, section, rng, dt_s=dt_s)
    hulls = []
    for o in hull_overrides:
        h = NOMINAL.with_(**o).validate()
        hulls.append(sample(rng, h) if sim.get("hull_spread") else h)
    return Physics(Hulls(hulls), base.tank, base.current, base.disturbance, dt_s=dt_s)


class RecordedSerial:
    """A pyserial-like endpoint that records every byte it carries on ``/uart``."""

    def __init__(self, serial, record, clock, node):
        self._s, self._record, self._clock, self.node = serial, record, clock, node

    @property
    def in_waiting(self):
        return self._s.in_waiting

    def read(self, size=1):
        data = self._s.read(size)
        if data:
            self._record.add("/uart", self._clock.now_us, node=self.node, direction="host_rx",
                             data=data.hex())
        return data

    def write(self, data):
        self._record.add("/uart", self._clock.now_us, node=self.node, direction="host_tx",
                         data=bytes(data).hex())
        return self._s.write(data)


class LockstepWorld(WorldBookkeeping):
    """Everything of a simulated tank run; see the module docstring."""

    def __init__(self, mission, seed=0, agents=None, faults=(), script=(), record=None,
                 ready_timeout_s=5.0, truth_every=10, signing_key=None, station=None):
        """``station``: None for the scripted station, or a callable
        ``station(mission, serial, mocap_source, clock, record, key)`` returning
        the ground station to step (the daemon, in ``flotilla run --sim``): an
        object with ``step()`` called at the end of every world step."""
        from ground_station.mission.simulation import AGENT_KINDS

        from drivers.mocap import open_mocap

        from .agents import make_agent
        from .air import Air
        from .mocap import VirtualMocap
        from .station import ScriptedStation

        sim = mission.simulation
        if sim.get("site_problem"):
            raise HilError(f"{mission.source}: simulation.site_size_m: {sim['site_problem']}")
        self.mission = mission
        self.seed = int(seed)
        seqs = np.random.SeedSequence(self.seed).spawn(5)
        self.rng = {name: np.random.default_rng(s)
                    for name, s in zip(("mocap", "air", "physics", "keys", "start"), seqs)}
        self.clock = SimClock()
        self.record = record if record is not None else Record()
        self.step_us = int(sim.get("step_ms", 10)) * 1000
        self.truth_every = int(truth_every)
        self.boats = fleet(mission)
        n = len(self.boats)
        self.faults = sorted(faults, key=lambda f: (f.at_s, f.index))
        for f in self.faults:
            if not isinstance(f, Fault):
                raise HilError(f"faults: {f!r} is not a parsed Fault (use hil_tests.faults)")

        # keys: the fleet's signing key, drawn from the seed (a run replays)
        key = None
        if mission.radio.get("signing"):
            key = signing_key or bytes(self.rng["keys"].integers(0, 256, 32, dtype=np.uint8))
        self.key = key

        # physics
        hulls = [dict(sim.get("hull", {}), **sim.get("boats", {}).get(b.name, {}).get("hull", {}))
                 for b in self.boats]
        self.physics = build_physics(mission, len(self.boats), hulls, self.rng["physics"],
                                     dt_s=self.step_us / 1e6)
        for i, pose in enumerate(start_poses(mission, self.boats, self.rng["start"])):
            self.physics.place(i, *pose)

        # motion capture
        mc = sim.get("mocap", {})
        self.mocap = VirtualMocap([b.rigid_body_id for b in self.boats], self.rng["mocap"],
                                  rate_hz=mission.mocap["rate_hz"],
                                  faults=[f for f in self.faults if f.subsystem == "mocap"],
                                  noise_position_m=mc.get("position_noise_m", 0.0003),
                                  noise_yaw_rad=mc.get("yaw_noise_rad", 0.002),
                                  latency_s=mc.get("latency_s", 0.005),
                                  undefined=tuple(b.rigid_body_id for b in self.boats
                                                  if sim.get("boats", {}).get(b.name, {}).get("mocap")
                                                  == "undefined"))
        self.mocap_source = open_mocap("hil", mocap=self.mocap)
        self.mocap_source.connect()

        # air: the station's module and one per boat, as the modules are really set
        self.air = Air(rng=self.rng["air"])
        for f in self.faults:
            if f.subsystem == "air":
                params = dict(f.params)
                node = params.pop("node", "all")
                self.air.add_fault(f.kind, node=None if node == "all" else node, start_s=f.at_s,
                                   end_s=math.inf if f.until_s is None else f.until_s, **params)
        radio = mission.radio
        radios = mission.radio_list
        sr = sim.get("station_radio", {})        # how radio 0's module is really set
        # one coordinator module per radio, each on its radio's channel (docs/daemon.md,
        # "Several radios"); named "station" when it is the only one
        self.station_names = station_names(mission)
        self.station_modules = []
        for k, (r, name) in enumerate(zip(radios, self.station_names)):
            real = sr if k == 0 else {}
            address = r.get("address") or STATION64 + k
            self.station_modules.append(self.air.add_module(
                real.get("address", address), name=name, module=radio["module"],
                api_mode=real.get("api_mode", radio["api_mode"]), baud=real.get("baud", r["baud"]),
                host_baud=r["baud"], my16=real.get("my16", 0xFFFE),
                channel=real.get("channel", r["channel"]), pan_id=real.get("pan_id", 0x3332)))
        self.station_module = self.station_modules[0]
        self.modules = []
        kinds = []
        # Boats are switched on one after another at seeded instants, and each
        # runs on its own oscillator (a Fio's 8 MHz ceramic resonator is good to
        # +-0.5 %, a MicroPython board's crystal to tens of ppm). Both matter on
        # a shared channel: boats booted in the same microsecond on perfect
        # clocks send their 1 Hz telemetry in the same instant forever, and with
        # Digi's RN = 0 every one of those frames collides, which no fleet does.
        self.boot_us, self.clock_ppm = [], []
        for b in self.boats:
            bs = sim.get("boats", {}).get(b.name, {})
            kind = bs.get("agents", agents or sim.get("agents", "host"))
            if kind not in AGENT_KINDS:
                raise HilError(f"agents: {kind!r} is not one of {', '.join(AGENT_KINDS)}")
            kinds.append(kind)
            self.boot_us.append(int(self.rng["start"].uniform(0.0, BOOT_SPREAD_S) * 1e6))
            tol = FIO_CLOCK_PPM if kind == "firmware" else BOARD_CLOCK_PPM
            self.clock_ppm.append(float(self.rng["start"].uniform(-tol, tol)))
            real = bs.get("radio", {})
            own = radios[getattr(b, "radio", 0)]      # the radio that carries this boat
            self.modules.append(self.air.add_module(
                real.get("address", b.xbee_address), name=b.name, module=radio["module"],
                api_mode=real.get("api_mode", 2), baud=real.get("baud", own["baud"]),
                host_baud=(FIO_UART_BAUD if kind == "firmware" else own["baud"])
                * (1.0 + self.clock_ppm[-1] * 1e-6),
                my16=real.get("my16", 0xFFFE), channel=real.get("channel", own["channel"]),
                pan_id=real.get("pan_id", 0x3332)))
        self.kinds = kinds
        self._inproc = [k == "host" for k in kinds]     # stepped in one call (no child to wait for)
        self._clock_rate = [1.0 + ppm * 1e-6 for ppm in self.clock_ppm]    # boat ms per world ms

        # boats' real code
        self.agents = []
        try:
            for b, kind in zip(self.boats, kinds):
                agent = make_agent(kind, system_id=b.system_id, key=key)
                self.agents.append(agent)
                info = agent.start()
                self.record.add("/events", 0, kind="boat_boot", boat=b.name, runtime=str(info.get("runtime")))
        except Exception:
            self.shutdown()
            raise
        self.powered = [True] * n
        self._local_ms = [0] * n
        self._rx = [b""] * n
        self._last_pulse = {}
        self._states = {}
        self._last_out = [None] * n      # each boat's last Observation (the same object: no news)

        self.station_serials = [RecordedSerial(m.serial(), self.record, self.clock, name)
                                for m, name in zip(self.station_modules, self.station_names)]
        self.station_serial = self.station_serials[0]
        if station is None and len(radios) > 1:
            self.shutdown()
            raise HilError(f"{mission.source}: the scripted station drives one radio; a mission "
                           f"with {len(radios)} radios runs with the daemon (flotilla run --sim)")
        if station is None:
            self.station = ScriptedStation(mission, self.station_serial, self.mocap_source,
                                           self.clock, self.record, key=key, script=script,
                                           ready_timeout_s=ready_timeout_s, module=radio["module"])
        else:
            # several radios: one serial port per radio, radio 0 first
            serial = self.station_serial if len(radios) == 1 else list(self.station_serials)
            self.station = station(mission, serial, self.mocap_source, self.clock, self.record, key)
        self._steps = 0
        self._active = set()
        self._closed = False

    # --- contract -----------------------------------------------------------
    def time(self):
        return self.clock.monotonic()

    def step(self):
        t_us = self.clock.now_us
        t1 = t_us + self.step_us
        self._faults(t_us)
        self.air.advance(t_us)
        live, rxs, outs, waiting = [], [], [], []
        agents, modules, powered = self.agents, self.modules, self.powered
        inproc = self._inproc
        boot_us, rate, local_ms = self.boot_us, self._clock_rate, self._local_ms
        for i in range(len(agents)):
            if not powered[i] or t1 <= boot_us[i]:
                continue
            # the boat's own milliseconds in this step: 10, now and then 9 or 11
            local = int((t1 - boot_us[i]) * rate[i]) // 1000
            if local <= local_ms[i]:
                continue            # switched on less than a millisecond ago
            rx = modules[i].host_read(t_us)
            if inproc[i]:
                outs.append(agents[i].step(local - local_ms[i], rx))
            else:                   # a child process: its reply is read once all are asked
                agents[i].send_step(local - local_ms[i], rx)
                waiting.append(len(outs))
                outs.append(None)
            local_ms[i] = local
            live.append(i)
            rxs.append(rx)
        for k in waiting:
            outs[k] = agents[live[k]].finish_step()
        rows = [_NO_PULSE] * len(agents)
        add, boats, states, last = self.record.add, self.boats, self._states, self._last_out
        for i, rx, out in zip(live, rxs, outs):
            seen = out is last[i]           # a skipped pass, or one that said what the last did
            if seen and not rx:
                rows[i] = out.pulse_us      # (host agent): nothing new to see
                continue
            last[i] = out
            if rx:
                add("/uart", t_us, node=boats[i].name, direction="host_rx", data=rx.hex())
            if out.tx:
                # written where in the step the boat's loop runs (its boot phase)
                tw = t_us + boot_us[i] % self.step_us
                modules[i].host_write(tw, out.tx)
                add("/uart", tw, node=boats[i].name, direction="host_tx", data=out.tx.hex())
            rows[i] = out.pulse_us
            if not seen and out.state is not None and (out.state, out.failsafe) != states.get(i):
                self._boat_state(i, t1, out)    # (an Observation seen before had its state looked at)
        # (one flat pass over the pairs: np.array over 50 tuples costs twice as much)
        pulses = np.fromiter(chain.from_iterable(rows), float, 2 * len(rows)).reshape(-1, 2)
        self._motors(t_us, rows, outs, live)     # they act from the step's start
        self.physics.step(self.step_us / 1e6, t_us / 1e6, pulses)
        self.clock.advance(self.step_us)
        eta = self.physics.hulls.eta
        self.mocap.advance(t1 / 1e6, eta)
        self.air.advance(t1)
        self.station.step()
        self._steps += 1
        if self._steps % self.truth_every == 0:
            self._truth(t1)

    def run(self, duration_s, progress=None):
        end_us = int(round(duration_s * 1e6))
        while self.clock.now_us < end_us:
            self.step()
            if progress is not None and self._steps % 100 == 0:
                progress(self.clock.now_us / 1e6)
        return self.record

    def shutdown(self):
        if getattr(self, "_closed", False):
            return
        self._closed = True
        for agent in getattr(self, "agents", []):
            try:
                agent.close()
            except Exception:   # noqa: BLE001 - close every agent whatever one does
                pass

    # --- internals ----------------------------------------------------------
    def _fresh_agent(self, i, t_us):
        from .agents import make_agent

        agent = make_agent(self.kinds[i], system_id=self.boats[i].system_id, key=self.key)
        agent.start()
        self.boot_us[i] = t_us
        self._local_ms[i] = 0
        return agent
