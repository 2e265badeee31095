"""Onboard switching: the dialect's new messages, the boats' rate and draw code on every
MicroPython runtime against the station's one rate function, and the mission setting.

The firmware's twin is in test_onboard_switching_firmware.py, the closed loop
in test_onboard_switching_hil.py.
"""

import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import dialect
from drivers.mavlink import switching as SW
from drivers.mavlink.link import MavlinkEndpoint
from drivers.mavlink.onboard_table import build_table
from ground_station.errors import MissionError
from ground_station.mission.loader import load_mission
from ground_station.model.rates import edge_rate_pair

sys.path.insert(0, str(Path(__file__).parent))
from scenarios import runtimes  # noqa: E402

TANK = Path("config/missions/tank_experiment.yaml")
RUNTIMES = ("cpython", "micropython-unix", "micropython-wasm")


@pytest.fixture(scope="module", autouse=True)
def table():
    runtimes.ensure_table()


# --- dialect -----------------------------------------------------------------------

def _round_trip(msg, key=None):
    a = MavlinkEndpoint(255, 190, signing_key=key, clock=lambda: 1.8e9)
    b = MavlinkEndpoint(1, 1, signing_key=key, clock=lambda: 1.8e9)
    wire = a.encode(msg)
    got = b.feed(wire)
    assert len(got) == 1, wire.hex()
    return wire, got[0]


def test_setup_counts_and_report_round_trip_signed_within_one_rf_payload():
    m = load_mission(TANK)
    table = SW.edge_table(m.K, m.beta, m.edges)
    pos = [t.position_m for t in m.tasks]
    msgs = SW.setup_messages(pos, 0.25, False, 0xDEADBEEF, table, 77)
    assert [x.get_type() for x in msgs] == ["FLOTILLA_SWITCH_TASKS", "FLOTILLA_SWITCH_EDGES"]
    key = bytes(range(32))
    wire, t = _round_trip(msgs[0], key)
    assert (t.seed, t.n_tasks, t.n_edges, t.config) == (0xDEADBEEF, 4, 4, 77)
    assert t.radius == -0.25                      # counter-clockwise: negative (MAVLink's rule)
    assert list(t.x[:4]) == [1000, 3500, 3500, 1000] and list(t.y[:4]) == [750, 750, 2250, 2250]
    wire_e, e = _round_trip(msgs[1], key)
    assert [(e.i[s], e.j[s]) for s in range(4)] == list(m.edges)
    assert list(e.k_fwd) == pytest.approx([0.01] * 4) and list(e.beta) == pytest.approx([0.005] * 4)
    assert (e.edge_base, e.n_edges, e.config) == (0, 4, 77)
    wire_c, c = _round_trip(SW.counts_message(65537, [4, 0, 0, 0], 77, settled_only=True), key)
    assert (c.epoch, list(c.x[:4]), c.config, c.flags) == (1, [4, 0, 0, 0], 77, 3)
    wire_s, s = _round_trip(SW.switch_message(123456, 7, 9, 0, 3), key)
    assert (s.time_boot_ms, s.switches, s.epoch, s.src, s.dst) == (123456, 7, 9, 0, 3)
    # every frame fits one 802.15.4 RF payload (100 B) and a Zigbee broadcast (92 B)
    assert max(len(w) for w in (wire, wire_e, wire_c, wire_s)) <= 92
    assert len(wire_e) == 10 + 59 + 2 + 13


def test_edges_split_over_messages_and_limits_refused():
    table = [(k, k + 1, 0.1 * k, 0.2, 0.0) for k in range(7)]
    pos = [(float(k), 0.0) for k in range(8)]
    msgs = SW.setup_messages(pos, 0.3, True, 1, table, 5)
    assert len(msgs) == 3 and msgs[0].radius == pytest.approx(0.3)
    assert [m.edge_base for m in msgs[1:]] == [0, 4]
    assert list(msgs[2].i[:3]) == [4, 5, 6] and msgs[2].n_edges == 7
    with pytest.raises(SW.ProtocolError, match="9 edges"):
        SW.setup_messages(pos, 0.3, True, 1, table + [(0, 7, 1, 1, 0)] * 2, 5)
    with pytest.raises(SW.ProtocolError, match="outside"):
        SW.setup_messages([(40.0, 0.0)], 0.3, True, 1, table[:1], 5)
    with pytest.raises(SW.ProtocolError, match="counts"):
        SW.counts_message(0, [256], 1)


def test_onboard_table_knows_the_messages_and_limits():
    t = build_table()
    d = dialect()
    for name in ("FLOTILLA_SWITCH_TASKS", "FLOTILLA_SWITCH_EDGES", "FLOTILLA_COUNTS", "FLOTILLA_SWITCH"):
        assert t[f"MSG_ID_{name}"] == getattr(d, f"MAVLINK_MSG_ID_{name}")
    assert (t["SWITCH_MAX_TASKS"], t["SWITCH_MAX_EDGES"], t["SWITCH_COUNTS_TIMEOUT_MS"]) == \
        (SW.MAX_TASKS, SW.MAX_EDGES, SW.COUNTS_TIMEOUT_MS)
    assert t["FLOTILLA_COUNTS_FLAGS_ENABLED"] == SW.FLAG_ENABLED


# --- the boats' rates and draws against the station ----------------------------------

def random_cases(rng, n):
    """Random graphs (up to 8 tasks and 8 edges), float32 gains and betas (what the boats get),
    random X and a task; betas large enough that Remark 1's reversal happens often."""
    cases = []
    for _ in range(n):
        m = int(rng.integers(2, 9))
        pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
        pick = rng.choice(len(pairs), size=min(len(pairs), int(rng.integers(1, 9))), replace=False)
        edges = sorted(pairs[k] for k in pick)
        table = [(i, j, SW._f32(rng.uniform(0, 0.5)), SW._f32(rng.uniform(0, 0.5)),
                  SW._f32(rng.choice([0.0, rng.uniform(0, 0.1)]))) for i, j in edges]
        x = [int(v) for v in rng.integers(0, 30, m)]
        task = int(rng.choice([a for e in edges for a in e]))
        cases.append((table, x, task))
    return cases


def station_rates(table, x, task):
    """Per-robot rates of leaving ``task`` from ground_station.model.rates (the allocator's function)."""
    xi = float(max(x[task], 1))
    out = []
    for a, b, kf, kr, beta in table:
        if task not in (a, b):
            continue
        if a == task:
            r, _ = edge_rate_pair(kf, kr, beta, xi, float(x[b]))
            out.append((b, r / xi))
        else:
            _, r = edge_rate_pair(kf, kr, beta, float(x[a]), xi)
            out.append((a, r / xi))
    return out


def _unhex(h):
    return struct.unpack("<d", bytes.fromhex(h))[0]


def run_check(runtime, reqs):
    rc, out, err = runtimes.run_script(runtime, runtimes.HOST / "switch_check.py", json.dumps(reqs).encode())
    assert rc == 0, err.decode(errors="replace")
    return json.loads(out)


def reference_draws(seed, sysid, total, n):
    """The draws as the docstring of flotboat/switching.py defines them, written again here."""
    mask = 0xFFFFFFFF
    h = (seed ^ ((sysid * 0x9E3779B9) & mask)) & mask
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & mask
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & mask
    h ^= h >> 16
    s = h or 0x6D2B79F5
    out = []
    for _ in range(n):
        s ^= (s << 13) & mask
        s ^= s >> 17
        s ^= (s << 5) & mask
        out.append((s, -math.log(((s >> 8) + 1) / 2**24) / total * 1000.0))
    return out


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_onboard_rates_equal_the_stations_for_random_counts(runtime):
    rng = np.random.default_rng(9)
    cases = random_cases(rng, 300)
    got = run_check(runtime, [{"op": "rates", "table": [list(e) for e in t], "x": x, "task": i}
                              for t, x, i in cases])
    reversed_seen = 0
    for (t, x, i), g in zip(cases, got):
        want = station_rates(t, x, i)
        assert [j for j, _ in g] == [j for j, _ in want]
        assert [_unhex(r) for _, r in g] == [r for _, r in want], (t, x, i)   # bit for bit (doubles)
        reversed_seen += any(kf * x[a] < beta * x[a] * x[b] or kr * x[b] < beta * x[a] * x[b]
                             for a, b, kf, kr, beta in t if i in (a, b))
    assert reversed_seen > 30       # the reversal of negative rates was exercised


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_draws_are_the_same_xorshift_and_exponential_on_every_runtime(runtime):
    reqs = [{"op": "draws", "seed": seed, "sysid": sysid, "total": total, "n": 200}
            for seed, sysid, total in ((1, 1, 0.02), (0xFFFFFFFF, 254, 3.5), (123456789, 7, 0.08))]
    reqs.append({"op": "pick", "states": [k << 22 for k in range(1024)],    # uniforms k / 1024
                 "rates": [[1, 0.25], [3, 0.0], [2, 0.75]]})
    got = run_check(runtime, reqs)
    for req, g in zip(reqs[:3], got[:3]):
        want = reference_draws(req["seed"], req["sysid"], req["total"], req["n"])
        assert [s for s, _ in g] == [s for s, _ in want]
        assert [_unhex(d) for _, d in g] == pytest.approx([d for _, d in want], rel=1e-15)
    picks = got[3]
    assert picks == [1] * 256 + [2] * 768      # 1/4 of the uniforms, exactly; never the zero rate


def test_draws_are_exponential_with_the_rate():
    """Over 20,000 draws the mean delay is 1/total within 3 standard errors and the
    fraction above the median is 1/2 (the uniform is 24 bits: no visible bias)."""
    got = run_check("cpython", [{"op": "draws", "seed": 42, "sysid": 3, "total": 0.5, "n": 20000}])[0]
    d = np.array([_unhex(h) for _, h in got]) / 1000.0
    assert abs(d.mean() - 2.0) < 3 * 2.0 / math.sqrt(d.size)
    assert abs((d > 2.0 * math.log(2)).mean() - 0.5) < 3 * 0.5 / math.sqrt(d.size)


# --- the mission setting ---------------------------------------------------------------

def _mission(tmp_path, text):
    p = tmp_path / "m.yaml"
    p.write_text(TANK.read_text() + text)
    return p


def test_switching_setting_default_scalar_and_mapping(tmp_path):
    assert load_mission(TANK).switching["mode"] == "station"
    assert load_mission(_mission(tmp_path, "switching: onboard\n")).switching == \
        {"mode": "onboard", "counts_rate_hz": 2.0, "setup_period_s": 2.0}
    s = load_mission(_mission(tmp_path, "switching: {mode: onboard, counts_rate_hz: 5}\n")).switching
    assert s["counts_rate_hz"] == 5.0 and s["mode"] == "onboard"


@pytest.mark.parametrize("text, problem", [
    ("switching: boats\n", "must be one of station, onboard"),
    ("switching: {mode: onboard, counts_rate_hz: 0}\n", "counts_rate_hz: must be > 0 Hz"),
    ("switching: {mode: onboard, rate: 2}\n", "unknown key 'rate'"),
    ("switching: {setup_period_s: 0.01}\n", "setup_period_s: must be >= 0.1 s"),
])
def test_switching_setting_errors_are_one_line(tmp_path, text, problem):
    with pytest.raises(MissionError) as err:
        load_mission(_mission(tmp_path, text))
    msg = str(err.value)
    assert problem in msg and "\n" not in msg and "m.yaml:" in msg


def test_onboard_refuses_a_graph_larger_than_the_boats_tables(tmp_path):
    tasks = "".join(f"  - {{name: t{k}, position_m: [{k}.0, 0.0]}}\n" for k in range(9))
    ring = "".join(f"  - [t{k}, t{(k + 1) % 9}]\n" for k in range(9))
    text = (f"name: big\nsite: mcoste_tank\nduration_s: 10\ntasks:\n{tasks}graph:\n{ring}"
            "team: {N: 9}\ninitial: [1, 1, 1, 1, 1, 1, 1, 1, 1]\ntarget: [1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
            "gains: {explicit: {" + ", ".join(f'"t{k}->t{(k + 1) % 9}": 0.1, "t{(k + 1) % 9}->t{k}": 0.1'
                                             for k in range(9)) + "}}\n")
    p = tmp_path / "big.yaml"
    p.write_text(text)
    assert load_mission(p).switching["mode"] == "station"
    p.write_text(text + "switching: onboard\n")
    with pytest.raises(MissionError, match="9 tasks, the boats' switching table holds 8"):
        load_mission(p)


# --- the station side: counting the boats' reports ------------------------------------

class _Rec:
    def __init__(self):
        self.items = []

    def add(self, topic, t_us, **fields):
        self.items.append((topic, fields))


class _Daemon:
    """What OnboardSwitching uses of the allocation: mission, fleet, pending, record, clock;
    what it publishes arrives in ``sent`` (the bus messages the radio bridges broadcast)."""

    def __init__(self, mission):
        from types import SimpleNamespace

        from drivers.bus import keys
        from ground_station.daemon.components.lockstep_bus import LockstepBus
        from ground_station.daemon.fleet import Fleet

        self.mission = mission
        self.fleet = Fleet(mission, 0.5)
        self.bus = LockstepBus(mission.site, wire=True)
        self._out = self.bus.subscriber(f"flotilla/{mission.site}/switching/*")
        self.reports = {b.name: self.bus.publisher(keys.switch(mission.site, b.name))
                        for b in mission.boats}
        self.record = _Rec()
        self.clock = SimpleNamespace(now_us=0, monotonic=lambda: 0.0)
        self.busy = False
        self.switches = {b.name: 0 for b in mission.boats}
        self.started_s = 0.0
        self.finished_s = None

    def pending(self, name):
        return self.busy

    @property
    def sent(self):
        self.bus.step()
        self._sent = getattr(self, "_sent", []) + [m for _, m in self._out.drain()]
        return self._sent


def _station(tmp_path):
    from ground_station.daemon.onboard_switching import OnboardSwitching

    d = _Daemon(load_mission(_mission(tmp_path, "switching: onboard\n")))
    for k, b in enumerate(d.mission.boats):
        d.fleet.command_sent(b.name, 0, 0.0)
    return d, OnboardSwitching(d, d.bus, np.random.default_rng(1))


def _report(sw, d, boat, n, src, dst, t):
    """A report crossing the bus (bytes: the wire layout) as the radio bridge passes it on."""
    from drivers.bus import SwitchReport

    d.reports[d.mission.boats[boat].name].put(SwitchReport(t, 0, n, 1, src, dst))
    d.bus.step()
    sw.take_reports(t)


def test_station_counts_reports_by_the_boats_counter(tmp_path):
    d, sw = _station(tmp_path)
    _report(sw, d, 0, 1, 0, 1, 1.0)
    _report(sw, d, 0, 1, 0, 1, 1.5)            # a repeat: not counted again
    _report(sw, d, 0, 3, 1, 2, 2.0)            # report 2 was lost: counted from the counter
    _report(sw, d, 1, 1, 0, 3, 2.5)
    assert d.switches == {"boat1": 3, "boat2": 1, "boat3": 0, "boat4": 0}
    assert sw.stats["repeats"] == 1 and sw.stats["lost_reports"] == 1
    assert d.fleet.commanded("boat1") == 2 and d.fleet.commanded("boat2") == 3
    _report(sw, d, 0, 1, 2, 1, 3.0)            # boat1 rebooted: its counter starts again
    assert d.switches["boat1"] == 4
    d.finished_s = 10.0
    _report(sw, d, 1, 2, 3, 2, 10.1)           # drawn before the end reached the boat
    assert d.switches["boat2"] == 1 and sw.stats["late"] == 1 and d.fleet.commanded("boat2") == 2


def test_station_re_places_a_boat_whose_reports_were_all_lost(tmp_path):
    d, sw = _station(tmp_path)
    b = d.mission.boats[2]
    sw.on_telemetry(b.name, 3, 5.0)
    assert d.fleet.commanded(b.name) == 3 and sw.stats["resyncs"] == 1
    sw.on_telemetry(b.name, -1, 6.0)                                     # no task yet: left alone
    assert d.fleet.commanded(b.name) == 3 and sw.stats["resyncs"] == 1
    d.busy = True                                                        # a go on its way: wait for it
    sw.on_telemetry(b.name, 1, 7.0)
    assert d.fleet.commanded(b.name) == 3


def test_station_broadcasts_setup_always_and_counts_once_started(tmp_path):
    d, sw = _station(tmp_path)

    def alive(t):          # every boat seen and heard at t (else the fleet counts it lost)
        for b in d.mission.boats:
            d.fleet.update_pose(b.name, 1.0, 0.75, 0.0, t)
            d.fleet.update_telemetry(b.name, {"state": 2}, t)
        d.fleet.tick(t)

    from drivers.bus import SwitchingCounts, SwitchingSetup

    alive(0.0)
    sw.tick(0.0)
    assert [type(m) for m in d.sent] == [SwitchingSetup]
    setup = d.sent[0]          # what the radios turn into FLOTILLA_SWITCH_TASKS and _EDGES
    assert setup.tasks == tuple(t.position_m for t in d.mission.tasks) and len(setup.edges) == 4
    assert setup.edges[0].k_ji == pytest.approx(0.01) and setup.radius_m == d.mission.circle_radius_m
    alive(1.0)
    sw.tick(1.0)
    assert len(d.sent) == 1                     # no counts before the start, setup every 2 s
    sw.start(1.0)
    sw.tick(1.0)
    c = d.sent[-1]
    assert type(c) is SwitchingCounts and c.counts == (4, 0, 0, 0) and c.enabled
    alive(1.2)
    sw.tick(1.2)
    assert len(d.sent) == 2                     # unchanged: repeated only at 2 Hz
    d.fleet.command_sent("boat1", 1, 1.3)
    sw.tick(1.3)                                # changed: at once, next epoch
    assert d.sent[-1].counts == (3, 1, 0, 0) and d.sent[-1].epoch == c.epoch + 1
    alive(1.8)
    sw.tick(1.8)
    assert d.sent[-1].epoch == c.epoch + 1 and len(d.sent) == 4
    sw.pause(1.9)
    assert not d.sent[-1].enabled and len(d.sent) == 5          # paused: at once, switching off
    alive(2.4)
    sw.tick(2.4)
    assert not d.sent[-1].enabled and type(d.sent[-2]) is SwitchingSetup   # ... repeated
    assert len(d.sent) == 7                                    # so, after the setup's 2 s repeat
    sw.resume(2.5)
    assert d.sent[-1].enabled
    sw.finish(2.6)
    assert not d.sent[-1].enabled               # the end: switching off
    assert len({m.config for m in d.sent}) == 1


# --- the boat's clock: when it may switch ----------------------------------------------

def _switcher(flags=1, rate=0.5):
    from hil_tests.agents.inprocess import _onboard

    _onboard()                       # onboard/ and the generated table on sys.path, the CPython shims
    from cpython_shim import ticks_add, ticks_diff
    from flotboat import switching
    from types import SimpleNamespace

    import mavlink_table as D

    sw = switching.Switcher(3)
    sw.on_tasks({"config": 9, "n_tasks": 2, "n_edges": 1, "x": [0, 2000] + [0] * 6, "y": [0] * 8,
                 "radius": -0.25, "seed": 77})
    sw.on_edges({"config": 9, "n_edges": 1, "edge_base": 0, "i": [0, 0, 0, 0], "j": [1, 0, 0, 0],
                 "k_fwd": [rate, 0, 0, 0], "k_rev": [rate, 0, 0, 0], "beta": [0.0] * 4})
    clock = SimpleNamespace(ticks_add=ticks_add, ticks_diff=ticks_diff)
    return sw, clock, D


def _counts(sw, now, epoch=1, x=(2, 0), flags=1):
    sw.on_counts({"config": 9, "epoch": epoch, "x": list(x) + [0] * 6, "flags": flags}, now)


def _first_switch(sw, clock, state, start, end, task=0, counts_every=None):
    for now in range(start, end, 10):
        if counts_every and now % counts_every == 0:
            _counts(sw, now)
        dst = sw.poll(now, task, state, clock, now)
        if dst >= 0:
            return now, dst
    return None


def test_boat_switches_only_on_fresh_enabled_counts_in_go_or_circle():
    sw, clock, D = _switcher()
    circle, go, idle = D.FLOTILLA_BOAT_STATE_CIRCLE, D.FLOTILLA_BOAT_STATE_GO, D.FLOTILLA_BOAT_STATE_IDLE
    assert _first_switch(sw, clock, circle, 0, 20000) is None          # no counts yet
    _counts(sw, 0)
    assert _first_switch(sw, clock, idle, 0, 20000, counts_every=1000) is None    # held: never
    hit = _first_switch(sw, clock, circle, 20000, 60000, counts_every=1000)
    assert hit and hit[1] == 1 and sw.switches == 1 and sw.x == [1, 1]    # applied to its copy of X
    assert sw.report_values()["src"] == 0 and sw.repeats == D.SWITCH_REPORT_REPEATS
    # counts stop coming: no switch after the timeout, however long it waits
    sw, clock, D = _switcher(rate=50.0)
    _counts(sw, 0)
    sw.poll(0, 0, circle, clock, 0)
    assert _first_switch(sw, clock, circle, D.SWITCH_COUNTS_TIMEOUT_MS + 10, 100000) is None
    # disabled (before the start, after the end) and transit-aware (GO not eligible)
    sw, clock, D = _switcher(rate=50.0)
    _counts(sw, 0, flags=0)
    assert _first_switch(sw, clock, circle, 0, 1500) is None
    _counts(sw, 0, flags=3)
    assert _first_switch(sw, clock, go, 0, 1500) is None
    assert _first_switch(sw, clock, circle, 0, 1500) is not None


def test_boat_clock_is_exponential_with_the_per_robot_rate_and_replays():
    """Delays to the first switch at 0.5 /s per robot over 400 seeds: mean 2 s within
    3 standard errors; the same seed and inputs give the same delay."""
    delays = []
    for seed in range(400):
        sw, clock, D = _switcher()
        sw.config = 0
        sw.on_tasks({"config": 9, "n_tasks": 2, "n_edges": 1, "x": [0] * 8, "y": [0] * 8,
                     "radius": 0.25, "seed": seed})
        sw.on_edges({"config": 9, "n_edges": 1, "edge_base": 0, "i": [0] * 4, "j": [1, 0, 0, 0],
                     "k_fwd": [0.5, 0, 0, 0], "k_rev": [0.5, 0, 0, 0], "beta": [0.0] * 4})
        hit = _first_switch(sw, clock, D.FLOTILLA_BOAT_STATE_CIRCLE, 0, 60000, counts_every=500)
        delays.append(hit[0] / 1000.0 if hit else 60.0)
    d = np.array(delays)
    assert abs(d.mean() - 2.0) < 3 * 2.0 / np.sqrt(d.size)
    sw, clock, D = _switcher()
    again = _first_switch(sw, clock, D.FLOTILLA_BOAT_STATE_CIRCLE, 0, 60000, counts_every=500)
    sw, clock, D = _switcher()
    assert _first_switch(sw, clock, D.FLOTILLA_BOAT_STATE_CIRCLE, 0, 60000, counts_every=500) == again


def test_link_budget_counts_the_onboard_streams_instead_of_commands(tmp_path):
    from drivers.mavlink.budget import link_budget

    station = link_budget(load_mission(TANK), n_boats=16, sample_frames=32)
    onboard = link_budget(load_mission(_mission(tmp_path, "switching: onboard\n")), n_boats=16, sample_frames=32)
    rates = {s["name"]: s["frames_per_s"] for s in onboard["streams"]}
    switches = 16 * 0.02                                    # N x the largest per-robot outflow
    assert rates["command"] == rates["command_ack"] == 0.0
    assert rates["switch_setup"] == pytest.approx(2 / 2.0)  # tasks + one edges message every 2 s
    assert rates["switch_counts"] == pytest.approx(2.0 + switches)
    assert rates["switch_report"] == pytest.approx(3 * switches)
    assert not onboard["frames_over_rf_limit"] and onboard["fits"]
    extra = onboard["directions"]["uplink"]["bytes_per_s"] - station["directions"]["uplink"]["bytes_per_s"]
    assert 150 < extra < 250      # setup ~91 B/s + counts ~121 B/s - the commands ~24 B/s: 3 % more uplink
    assert {s["name"] for s in station["streams"]}.isdisjoint({"switch_setup", "switch_counts"})
