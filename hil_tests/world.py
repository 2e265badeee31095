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

import numpy as np

from .agents.base import pulses_equal
from .clock import SimClock
from .faults import Fault
from .record import Record

STATION64 = 0x0013A20040000001
BOOT_SPREAD_S = 1.0             # boats are powered on at seeded times in [0, 1) s
FIO_UART_BAUD = 58_824          # 57,600 requested at 8 MHz with U2X: UBRR 16 -> 8e6 / (8 * 17)
_DIGI_OUI = 0x0013A200_00000000


class HilError(RuntimeError):
    """The harness itself cannot run (a component missing or broken)."""


def fleet(mission):
    """The mission's boats; a team given only as N gets boat1..N, ids 1..N, bodies 1..N."""
    if mission.boats:
        return list(mission.boats)
    from ground_station.mission.types import Boat

    return [Boat(f"boat{i}", i, _DIGI_OUI | 0x40A1B200 | i, i) for i in range(1, mission.n_robots + 1)]


def start_poses(mission, boats, rng):
    """Boats start spread on a small ring around the task they are counted at initially."""
    sim = mission.simulation
    if isinstance(sim.get("start"), list):
        return [tuple(p) for p in sim["start"]]
    poses = []
    counts = list(int(c) for c in mission.initial)
    order = [i for i, c in enumerate(counts) for _ in range(c)]
    r = float(mission.circle_radius_m)
    for k, boat in enumerate(boats):
        override = sim.get("boats", {}).get(boat.name, {}).get("start")
        if override:
            poses.append(tuple(override))
            continue
        task = order[k % len(order)] if order else 0
        cx, cy = mission.tasks[task].position_m
        same = [j for j in range(len(boats)) if order and order[j % len(order)] == task]
        ang = 2 * math.pi * same.index(k) / max(len(same), 1)
        poses.append((cx + 0.6 * r * math.cos(ang), cy + 0.6 * r * math.sin(ang),
                      float(rng.uniform(-math.pi, math.pi))))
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


class LockstepWorld:
    """Everything of a simulated tank run; see the module docstring."""

    def __init__(self, mission, seed=0, agents=None, faults=(), script=(), record=None,
                 ready_timeout_s=5.0, truth_every=10, signing_key=None):
        from ground_station.mission.simulation import AGENT_KINDS

        from drivers.mocap import open_mocap

        from .agents import make_agent, step_many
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
        self._step_many = step_many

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
        sr = sim.get("station_radio", {})
        self.station_module = self.air.add_module(
            sr.get("address", STATION64), name="station", module=radio["module"],
            api_mode=sr.get("api_mode", radio["api_mode"]), baud=sr.get("baud", radio["baud"]),
            host_baud=radio["baud"], my16=sr.get("my16", 0xFFFE), channel=sr.get("channel", 0x0C),
            pan_id=sr.get("pan_id", 0x3332))
        self.modules = []
        kinds = []
        for b in self.boats:
            bs = sim.get("boats", {}).get(b.name, {})
            kind = bs.get("agents", agents or sim.get("agents", "host"))
            if kind not in AGENT_KINDS:
                raise HilError(f"agents: {kind!r} is not one of {', '.join(AGENT_KINDS)}")
            kinds.append(kind)
            real = bs.get("radio", {})
            self.modules.append(self.air.add_module(
                real.get("address", b.xbee_address), name=b.name, module=radio["module"],
                api_mode=real.get("api_mode", 2), baud=real.get("baud", radio["baud"]),
                host_baud=FIO_UART_BAUD if kind == "firmware" else radio["baud"],
                my16=real.get("my16", 0xFFFE), channel=real.get("channel", 0x0C),
                pan_id=real.get("pan_id", 0x3332)))
        self.kinds = kinds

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
        # boats are switched on one after another, not in the same microsecond
        # (identical boot times would line up their 1 Hz telemetry forever and
        # collide it on the air every second, which no real fleet does)
        self.boot_us = [int(self.rng["start"].uniform(0.0, BOOT_SPREAD_S) * 1e6) // self.step_us
                        * self.step_us for _ in range(n)]
        self.powered = [True] * n
        self._rx = [b""] * n
        self._last_pulse = {}

        self.station = ScriptedStation(mission, self.station_module.serial(), self.mocap_source,
                                       self.clock, self.record, key=key, script=script,
                                       ready_timeout_s=ready_timeout_s, module=radio["module"])
        self._steps = 0
        self._active = set()
        self._closed = False

    # --- contract -----------------------------------------------------------
    def time(self):
        return self.clock.monotonic()

    def step(self):
        t_us = self.clock.now_us
        dt_ms = self.step_us // 1000
        self._faults(t_us)
        self.air.advance(t_us)
        live = [i for i in range(len(self.agents)) if self.powered[i] and t_us >= self.boot_us[i]]
        rxs = [self.modules[i].host_read(t_us) for i in live]
        outs = self._step_many([self.agents[i] for i in live], dt_ms, rxs) if live else []
        t1 = t_us + self.step_us
        pulses = np.full((len(self.agents), 2), np.nan)
        for i, rx, out in zip(live, rxs, outs):
            if rx:
                self.record.add("/uart", t_us, node=self.boats[i].name, direction="host_rx", data=rx)
            if out.tx:
                self.modules[i].host_write(t1, out.tx)
                self.record.add("/uart", t1, node=self.boats[i].name, direction="host_tx", data=out.tx)
            pulses[i] = out.pulse_us
            self._boat_state(i, t1, out)
        self._motors(t1, pulses, outs, live)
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

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()

    # --- internals ----------------------------------------------------------
    def _faults(self, t_us):
        t = t_us / 1e6
        for f in self.faults:
            if f.subsystem not in ("station", "boat"):
                continue
            on = f.active(t)
            was = f.index in self._active
            if on == was:
                continue
            (self._active.add if on else self._active.discard)(f.index)
            self.record.add("/events", t_us, kind=f.kind + ("_start" if on else "_end"), **f.params)
            if f.kind == "heartbeat_off":
                self.station.suppress["heartbeat"] = on
            elif f.kind == "poses_off":
                self.station.suppress["poses"] = on
            elif f.kind == "boat_off":
                i = [b.name for b in self.boats].index(f.params["boat"])
                if on:
                    self.agents[i].close()
                    self.powered[i] = False
                else:
                    self.agents[i] = self._reboot(i)
                    self.powered[i] = True

    def _reboot(self, i):
        from .agents import make_agent

        agent = make_agent(self.kinds[i], system_id=self.boats[i].system_id, key=self.key)
        agent.start()
        return agent

    def _boat_state(self, i, t_us, out):
        st = (out.state, out.failsafe)
        prev = getattr(self, "_states", {}).get(i)
        if st != prev and out.state is not None:
            self.__dict__.setdefault("_states", {})[i] = st
            self.record.add("/boat/state", t_us, boat=self.boats[i].system_id, state=out.state,
                            failsafe=out.failsafe)

    def _motors(self, t_us, pulses, outs, live):
        """Record each boat's pulse pair when it changes (NaN: no pulse)."""
        perm = {i: (o.left, o.right) for i, o in zip(live, outs)}
        for i in range(len(self.boats)):
            new = (float(pulses[i, 0]), float(pulses[i, 1]))
            old = self._last_pulse.get(i)
            if old is not None and pulses_equal(old, new):
                continue
            self._last_pulse[i] = new
            lp, rp = perm.get(i, (0, 0))
            self.record.add("/boat/motors", t_us, boat=self.boats[i].system_id,
                            left_us=new[0], right_us=new[1], left_permille=int(lp),
                            right_permille=int(rp))

    def _truth(self, t_us):
        eta, nu = self.physics.hulls.eta, self.physics.hulls.nu
        for i, b in enumerate(self.boats):
            self.record.add("/truth/pose", t_us, boat=b.system_id, x_m=float(eta[i, 0]),
                            y_m=float(eta[i, 1]), yaw_rad=float(eta[i, 2]), u_mps=float(nu[i, 0]),
                            v_mps=float(nu[i, 1]), r_radps=float(nu[i, 2]))
