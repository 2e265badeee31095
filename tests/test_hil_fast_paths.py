"""The fast paths of the 50-boat fleet against the code they replaced, on real data.

Each reference below is the previous implementation, kept here verbatim:
the table-driven CRC of the boats' MAVLink codec (on every runtime), the
XBee escaping, the exact-pair UART line's ready times (now computed when
asked), the record's digest (now hashed when asked), and the air's shared
host bytes per broadcast. Inputs are the bytes of a real lockstep run where
the path carries them, plus seeded random data.
"""

import hashlib
import json
import random
from bisect import bisect_right

import pytest

from drivers.xbee import frames as XF
from hil_tests.air import uart as U
from hil_tests.record import Record
from scenarios import runtimes

# --- references (the replaced code) -------------------------------------------


def crc16_bitwise(data, crc=0xFFFF):
    for b in data:
        t = (b ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def escape_loop(data):
    out = bytearray()
    for b in data:
        if b in XF.SPECIAL_BYTES:
            out.append(XF.ESCAPE)
            out.append(b ^ XF.ESCAPE_XOR)
        else:
            out.append(b)
    return bytes(out)


class EagerExactLine:
    """The exact-pair branch of UartLine before: one ready time per byte at write."""

    def __init__(self, tx_baud, rx_baud):
        self.bit_tx_us = 1e6 / float(tx_baud)
        self.tick_us = 1e6 / float(rx_baud) / U.TICKS
        self.free_at_us = 0.0
        self.arrival_us, self.data, self._base, self._read = [], bytearray(), 0, 0

    def write(self, t_us, data):
        if not data:
            return self.free_at_us
        t = max(float(t_us), self.free_at_us)
        frame = 10 * self.bit_tx_us
        n = len(data)
        tick = self.tick_us
        ready = U.STOP_LAST_TICK * tick
        self.arrival_us += [-(-(t + k * frame) // tick) * tick + ready for k in range(n)]
        self.data += data
        t += n * frame
        self.free_at_us = t
        return t

    def read(self, t_us):
        lo = self._read - self._base
        hi = bisect_right(self.arrival_us, t_us, lo)
        out = bytes(self.data[lo:hi])
        self._read = self._base + hi
        if hi >= U._TRIM:
            del self.data[:hi]
            del self.arrival_us[:hi]
            self._base += hi
        return out

    def waiting(self, t_us):
        lo = self._read - self._base
        return bisect_right(self.arrival_us, t_us, lo) - lo


def digest_eager(entries):
    h = hashlib.sha256()
    for topic, t_us, fields in entries:
        h.update(f"{topic}|{t_us}|{fields!r}\n".encode())
    return h.hexdigest()


# --- a real run -----------------------------------------------------------------


@pytest.fixture(scope="module")
def run():
    """8 simulated s of the tank mission with host agents, commands, a mocap dropout."""
    return _same_run()


def uart_bytes(run):
    return [(t, m["node"], m["direction"], bytes.fromhex(m["data"]))
            for t, m in run.record.topic("/uart")]


# --- CRC ----------------------------------------------------------------------

CRC_CHECK = r"""
import sys
if sys.implementation.name != "micropython":
    import cpython_shim
    cpython_shim.install()
from flotboat import mavlink
def ref(data, crc=0xFFFF):
    for b in data:
        t = (b ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc
x = 12345
bad = 0
n = 0
for i in range(400):
    data = bytearray()
    for k in range(i % 97):
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF
        data.append((x >> 16) & 0xFF)
    for crc in (0xFFFF, 0, x & 0xFFFF, 0x1FFFF + i, -1 - i):
        n += 1
        if mavlink.crc16(data, crc) != ref(data, crc) or mavlink.crc16(bytes(data), crc) != ref(data, crc):
            bad += 1
    for b in range(256):
        if i == 0 and mavlink._crc_byte(b, x & 0xFFFF) != ref(bytes((b,)), x & 0xFFFF):
            bad += 1
print(n, bad)
"""


@pytest.mark.parametrize("runtime", runtimes.RUNTIMES)
def test_crc_table_equals_bitwise_on_every_runtime(runtime, tmp_path):
    runtimes.ensure_table()
    script = tmp_path / "crc_check.py"
    script.write_text(CRC_CHECK)
    rc, out, err = runtimes.run_script(runtime, script)
    assert rc == 0, err.decode(errors="replace")
    n, bad = (int(v) for v in out.split())
    assert (n, bad) == (2000, 0)


def test_crc_table_on_real_frames(run):
    import sys

    runtimes.ensure_table()
    for p in (str(runtimes.BUILD), str(runtimes.ONBOARD), str(runtimes.HOST)):
        if p not in sys.path:
            sys.path.insert(0, p)
    import cpython_shim

    cpython_shim.install()
    from flotboat import mavlink

    n = 0
    for _t, _node, _d, data in uart_bytes(run):
        for crc in (0xFFFF, 0x1234):
            assert mavlink.crc16(data, crc) == crc16_bitwise(data, crc)
        n += 1
    assert n > 1000


# --- escaping -----------------------------------------------------------------


def test_escape_equals_loop_on_real_and_random_frames(run):
    from drivers.xbee.decoder import FrameDecoder

    decoders = {}
    seen, seen_special = 0, 0
    for _t, node, direction, data in uart_bytes(run):
        dec = decoders.setdefault((node, direction), FrameDecoder(escaped=True))
        for frame in dec.feed(data):
            fd = XF.build_frame_data(frame)
            body = len(fd).to_bytes(2, "big") + fd + bytes((XF.checksum(fd),))
            assert XF.escape(body) == escape_loop(body)
            seen += 1
            seen_special += any(b in XF.SPECIAL_BYTES for b in body)
    assert seen > 500 and seen_special > 10
    rng = random.Random(3)
    for _ in range(5000):
        d = bytes(rng.choice((0x7E, 0x7D, 0x11, 0x13, 0x5D, 0x5E, 0x31, 0x33, rng.randrange(256)))
                  for _ in range(rng.randrange(0, 50)))
        for form in (d, bytearray(d), memoryview(d), list(d)):
            out = XF.escape(form)
            assert out == escape_loop(d) and type(out) is bytes


# --- UART ready times -----------------------------------------------------------


def _drive(lines, writes, reads_per_write, rng):
    new, old = lines
    t = 0.0
    for data in writes:
        # gaps, back-to-back writes and a bounded backlog (a write while the line is busy)
        t = max(t + rng.choice((0.0, 3.0, 50.0, 500.0, 5000.0)) + rng.random(),
                new.free_at_us - rng.choice((0.0, 0.0, 100.0, 2000.0)))
        assert new.write(t, data) == old.write(t, data)
        for _ in range(reads_per_write):
            tr = t + rng.uniform(-100.0, 20_000.0)
            tr = max(tr, 0.0)
            assert new.waiting(tr) == old.waiting(tr)
            assert new.read(tr) == old.read(tr)
        s, e = new._base, new._base + len(new.data)
        assert new.arrival_us == old.arrival_us
        if e > s:
            i = rng.randrange(s, e)
            assert new.segment(i, e) == (old.arrival_us[i - old._base:], bytes(old.data[i - old._base:]))
            assert new.arrival(i) == old.arrival_us[i - old._base]
    for tr in (float("inf"), float("-inf"), float("nan")):
        assert new.waiting(tr) == old.waiting(tr)
    assert new.read(float("inf")) == old.read(float("inf"))


@pytest.mark.parametrize("bauds", [(115200, 115200 * (1 + 23e-6)), (57600, 57600 * (1 - 29e-6)),
                                   (57600, 58824), (115200, 115200)])
def test_exact_line_equals_eager_ready_times_on_real_bytes(run, bauds, monkeypatch):
    monkeypatch.setattr(U, "_TRIM", 300)        # trim often: the base moves under the reads
    writes = [d for _t, _n, _d, d in uart_bytes(run)][:3000]
    new, old = U.UartLine(*bauds), EagerExactLine(*bauds)
    assert new.exact
    _drive((new, old), writes, 2, random.Random(sum(bauds)))
    assert new.bytes_received == new.bytes_sent == sum(map(len, writes))


@pytest.mark.parametrize("air_faults", [False, True])
def test_shared_host_bytes_give_the_same_run(run, air_faults, monkeypatch):
    """The air's host bytes shared by every receiver of a broadcast, and the fault-free
    verdict, against one ModuleCore.rx_to_host and one LinkFaults.verdict per receiver."""
    from hil_tests.air import air as air_mod
    from hil_tests.air import faults as faults_mod
    from hil_tests.air import module as module_mod

    new = run if not air_faults else _same_run(air_faults=True)

    class Forgetful(dict):
        def __setitem__(self, key, value):
            pass

    class PerReceiver(module_mod.Heard):
        __slots__ = ()

        def __init__(self, sender):
            super().__init__(sender)
            self.host_bytes = Forgetful()

    class AlwaysAsk(list):
        def __bool__(self):
            return True

    init = faults_mod.LinkFaults.__init__

    def asking_init(self, rng):
        init(self, rng)
        self.faults = AlwaysAsk()

    monkeypatch.setattr(air_mod, "Heard", PerReceiver)
    monkeypatch.setattr(faults_mod.LinkFaults, "__init__", asking_init)
    ref = _same_run(air_faults)
    assert ref.record.entries == new.record.entries
    assert ref.record.digest() == new.record.digest()
    assert ref.world.air.stats() == new.world.air.stats()


def _same_run(air_faults=False):
    from ground_station.mission.loader import load_mission
    from hil_tests.run import run_mission

    mission = load_mission(runtimes.ROOT / "config" / "missions" / "tank_experiment.yaml")
    faults = [{"at_s": 5, "until_s": 7, "kind": "mocap_dropout", "body": 1}]
    if air_faults:
        faults += [{"at_s": 3, "until_s": 6, "kind": "loss", "p": 0.3},
                   {"at_s": 4, "until_s": 5, "kind": "air_latency", "latency_s": 0.02}]
    script = {"faults": faults,
              "commands": [{"at_s": 2, "send": "go", "boat": b.name, "task": t}
                           for b, t in zip(mission.boats, mission.task_names)]}
    return run_mission(mission, script, seed=5, agents="host", duration_s=8.0)


# --- record digest ----------------------------------------------------------------


def test_lazy_digest_equals_eager_digest_of_a_real_run(run):
    rec = run.record
    assert rec.digest() == digest_eager(rec.entries)
    # asked in the middle, then more entries: still the digest of all of them
    r = Record()
    for k, (topic, t, fields) in enumerate(rec.entries[:5000]):
        r.add(topic, t, **fields)
        if k in (0, 17, 2500):
            assert r.digest() == digest_eager(r.entries)
    assert r.digest() == digest_eager(rec.entries[:5000])
    assert json.dumps(r.entries) == json.dumps(rec.entries[:5000])


# --- boats skip the pose relays that are all other boats' ---------------------------


def _fleet(n_boats, tmp_path, signing=True):
    """hil_fleet50 cut to its first ``n_boats`` boats (the relay then needs several messages)."""
    from ground_station.mission.loader import load_mission

    src = (runtimes.ROOT / "config" / "missions" / "hil_fleet50.yaml").read_text().splitlines()
    keep = [ln for ln in src if not ln.strip().startswith("- {name: boat")
            or int(ln.split("system_id:")[1].split(",")[0]) <= n_boats]
    per_task = [n_boats // 10 + (1 if k < n_boats % 10 else 0) for k in range(10)]
    text = "\n".join(keep).replace("initial: [5, 5, 5, 5, 5, 5, 5, 5, 5, 5]", f"initial: {per_task}")
    text = text.replace("target: [5, 5, 5, 5, 5, 5, 5, 5, 5, 5]", f"target: {per_task}")
    if not signing:
        text = text.replace("radio:\n", "radio:\n  signing: false\n")
    path = tmp_path / f"fleet{n_boats}-{signing}.yaml"
    path.write_text(text)
    return load_mission(path)


def test_skipping_relays_for_other_boats_changes_nothing_else(tmp_path, monkeypatch):
    """Every boat hears every relay message; the ones with none of its slots are dropped
    before their CRC and signature are checked. The run is the same as when each is
    checked and then ignored, and most relay messages are skipped by each boat. Signed,
    the boats' signing clocks rise only on the frames they check (they may not rise on
    unchecked ones), so their telemetry's timestamps differ but nothing they do does."""
    from hil_tests.world import LockstepWorld

    def run(mission):
        with LockstepWorld(mission, seed=2, agents="host") as world:
            world.run(4.0)
            parsers = [a.boat.parser for a in world.agents]
            return world.record, [p.skipped for p in parsers], [p.good for p in parsers]

    signed, unsigned = _fleet(24, tmp_path), _fleet(24, tmp_path, signing=False)   # 3 relays a cycle
    new, skipped, good = run(signed)
    assert min(skipped) > max(good) / 3, (skipped, good)   # 2 of 3 relays skipped, beside HB and commands
    new_unsigned, _, _ = run(unsigned)

    from hil_tests.agents import inprocess

    boat_cls = inprocess._onboard()["Boat"]
    init = boat_cls.__init__

    def checking_all(self, *a, **k):
        init(self, *a, **k)
        self.parser.for_others = None

    monkeypatch.setattr(boat_cls, "__init__", checking_all)
    ref, skipped, _ = run(signed)
    assert skipped == [0] * 24
    acts = ("/truth/pose", "/boat/motors", "/boat/state")
    assert [e for e in ref.entries if e[0] in acts] == [e for e in new.entries if e[0] in acts]
    assert run(unsigned)[0].entries == new_unsigned.entries


def test_boats_past_the_first_relay_message_get_their_poses_on_micropython(tmp_path):
    """On unix MicroPython, boats 9..12 find their slots in the second relay message of each
    cycle (sysid_base 9) and circle; the first message is skipped, not counted as damage."""
    from hil_tests.run import run_mission

    mission = _fleet(12, tmp_path)
    res = run_mission(mission, None, seed=3, agents="micropython", duration_s=3.0)
    status = {}
    for _t, m in res.record.topic("/station/rx"):
        if m["message"] == "FLOTILLA_BOAT_STATUS":
            status[m["boat"]] = m
    assert sorted(status) == list(range(1, 13))
    for sysid in range(1, 13):
        s = status[sysid]
        assert s["pose_age_ms"] < 500, s              # its own relay slot arrives at 5 Hz
        assert s["rx_bad_crc"] == 0 and s["rx_bad_signature"] == 0, s
