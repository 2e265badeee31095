"""The run record streamed to disk (MCAP, Foxglove poses), the radio's .tlog, and what the
daemon records beside its decisions (rates, link statistics)."""

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ground_station.cli import main
from ground_station.commands.run import run_sim
from ground_station.daemon.radio_bridge import SIGNING_EPOCH_S
from ground_station.daemon.tlog import TlogWriter, read_tlog, tlog_path
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record, StreamingRecord, read_mcap, read_metadata

TANK = "config/missions/tank_experiment.yaml"
ROOT = Path(__file__).resolve().parents[1]


def plain(entries):
    """Entries as they come back from JSON (tuples become lists)."""
    return [(t, us, json.loads(json.dumps(m))) for t, us, m in entries]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """One 20 s `flotilla run --sim` of the tank experiment with its files."""
    log = tmp_path_factory.mktemp("run") / "run.mcap"
    assert main(["run", TANK, "--sim", "--seed", "3", "--duration", "20", "--log", str(log),
                 "--json"]) == 0
    return log, read_mcap(log)


# --- streaming ------------------------------------------------------------------------

def test_an_unfinished_file_holds_everything_but_the_last_100_ms(tmp_path):
    """The file as a killed writer leaves it (its bytes at that instant, unfinished) reads
    back as a prefix of the record holding every entry older than 100 ms."""
    path = tmp_path / "s.mcap"
    rec = StreamingRecord(str(path))
    for k in range(1000):                      # 10 s of 10 ms steps, a boat's bytes out of order
        t = k * 10_000
        rec.add("/mocap/frame", t, frame=k, stamp_s=k / 100, boat=[1, 2], x_m=[0.01 * k, 1.0],
                y_m=[1.0, 2.0], yaw_rad=[0.5, -0.5], valid=[True, k % 3 > 0])
        rec.add("/uart", t + 3_000, node="boat1", direction="host_tx", data=b"\x01\x02")
        rec.add("/daemon/counts", t, x=[k % 4, 4 - k % 4], team=4)
        if k % 89 == 0:
            killed = tmp_path / "killed.mcap"
            killed.write_bytes(path.read_bytes())
            got = read_mcap(killed)
            want = plain(rec.entries)
            assert got == want[:len(got)]                       # a prefix, nothing altered
            old = [e for e in want if e[1] < t - 100_000]
            assert len(got) >= len(old), (t, len(got), len(old))
    assert rec.chunks >= 1000 * 10_000 // 100_000              # a chunk at least every 100 ms
    rec.close()
    assert read_mcap(path) == plain(rec.entries)


def test_a_streamed_record_keeps_the_digest_and_bounded_memory(tmp_path):
    mem = Record()
    kept = StreamingRecord(str(tmp_path / "a.mcap"))
    lean = StreamingRecord(str(tmp_path / "b.mcap"), keep=False)
    for k in range(3000):
        for r in (mem, kept, lean):
            r.add("/x", k * 7_000, k=k, v=k / 3.0, nan=float("nan"))
    assert mem.digest() == kept.digest() == lean.digest()
    assert len(lean.entries) < 100 and len(kept.entries) == 3000
    lean.close()
    assert read_mcap(tmp_path / "b.mcap") == plain(mem.entries)


KILLER = textwrap.dedent("""
    import os, signal, sys
    from hil_tests.world import LockstepWorld
    step = LockstepWorld.step
    def killing_step(self):
        step(self)
        if self.clock.now_us >= {kill_us}:
            os.kill(os.getpid(), signal.SIGKILL)
    LockstepWorld.step = killing_step
    from ground_station.cli import main
    sys.exit(main(["run", {mission!r}, "--sim", "--seed", "4", "--duration", "30",
                   "--log", {log!r}]))
""")


def test_flotilla_run_killed_with_sigkill_leaves_all_but_its_last_100_ms(tmp_path):
    """A real `flotilla run --sim` process SIGKILLed at a known simulated time: its
    unfinished MCAP and .tlog hold everything recorded up to 100 ms before the kill."""
    kill_us = 3_370_000
    log = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", KILLER.format(kill_us=kill_us, mission=TANK,
                                                              log=str(log))],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert not log.read_bytes().endswith(b"\x89MCAP0\r\n")      # the writer never finished it
    got = read_mcap(log)
    # the same run in this process, to the kill time
    ref = Record()

    class Stop(Exception):
        pass

    def stop(t, _daemon):
        if t * 1e6 >= kill_us:
            raise Stop

    with pytest.raises(Stop):
        run_sim(load_mission(TANK), seed=4, duration_s=30.0, progress=stop, record=ref)
    want = plain(ref.entries)
    assert got == want[:len(got)]
    old = [e for e in want if e[1] < kill_us - 100_000]
    assert len(got) >= len(old) > 1000
    assert read_metadata(log)["flotilla"]["seed"] == "4"
    # the .tlog too: every frame older than 100 ms (Unix time of the simulated clock)
    frames = read_tlog(tlog_path(log))
    assert frames[-1][0] >= SIGNING_EPOCH_S + kill_us / 1e6 - 0.1
    # and flotilla recover turns the file into a finished, indexed one
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(log), "--out", str(fixed)]) == 0
    from mcap.reader import make_reader

    with open(fixed, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary.statistics.message_count >= len(got)
    assert read_mcap(fixed) == got


# --- Foxglove --------------------------------------------------------------------------

def test_poses_are_in_foxglove_schemas(sim_run):
    """Foxglove recognises a JSON channel by its schema name; the fields are those of its
    message-schema pages (FrameTransform: timestamp, parent_frame_id, child_frame_id,
    translation, rotation; PosesInFrame: timestamp, frame_id, poses[{position, orientation}])."""
    from mcap.reader import make_reader

    log, entries = sim_run
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        by_topic = {c.topic: (c, schemas[c.schema_id]) for c in summary.channels.values()}
        for topic, name in (("/foxglove/tf", "foxglove.FrameTransforms"),
                            ("/foxglove/poses", "foxglove.PosesInFrame")):
            ch, sc = by_topic[topic]
            assert (sc.name, sc.encoding, ch.message_encoding) == (name, "jsonschema", "json")
        tf_schema = json.loads(by_topic["/foxglove/tf"][1].data)
        assert tf_schema["properties"]["transforms"]["items"]["required"] == \
            ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
        tfs = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/foxglove/tf"])]
        poses = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/foxglove/poses"])]
    # at most 30 frames a second for the viewer: a frame 1/30 s after the last one shown
    frames, due = [], None
    for tp, t, m in entries:
        if tp == "/mocap/frame" and (due is None or t >= due):
            due = due + 33_333 if due is not None and t < due + 33_333 else t + 33_333
            if any(m["valid"]):
                frames.append((t, m))
    assert len(poses) == len(frames) > 20 * 29
    for (ns, p), (t, m) in zip(poses, frames):
        assert ns == t * 1000 and set(p) == {"timestamp", "frame_id", "poses"} and p["frame_id"] == "tank"
        assert p["timestamp"]["sec"] * 10**9 + p["timestamp"]["nsec"] == ns
        valid = [i for i, ok in enumerate(m["valid"]) if ok]
        assert len(p["poses"]) == len(valid)
        for pose, i in zip(p["poses"], valid):
            pos, q = pose["position"], pose["orientation"]
            assert set(q) == set("xyzw") and set(pos) == set("xyz")
            assert (pos["x"], pos["y"], pos["z"]) == (m["x_m"][i], m["y_m"][i], 0.0)
            d = 2 * math.atan2(q["z"], q["w"]) - m["yaw_rad"][i]
            assert math.atan2(math.sin(d), math.cos(d)) == pytest.approx(0, abs=1e-9)
    mocap_tfs = [(ns, d) for ns, d in tfs if "/" not in d["transforms"][0]["child_frame_id"]]
    assert len(mocap_tfs) == len(frames)
    ns, d = mocap_tfs[-1]
    t, m = frames[-1]
    assert [tf["child_frame_id"] for tf in d["transforms"]] == \
        [f"boat{b}" for b, ok in zip(m["boat"], m["valid"]) if ok]
    for tf in d["transforms"]:
        assert set(tf) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
        assert tf["parent_frame_id"] == "tank"
        assert tf["timestamp"]["sec"] * 10**9 + tf["timestamp"]["nsec"] == ns
    assert any(d["transforms"][0]["child_frame_id"] == "boat1/truth" for _, d in tfs)


# --- rates, link statistics, operator actions -------------------------------------------

def test_the_daemon_records_its_rates_when_they_change(sim_run):
    _, entries = sim_run
    rates = [(t, m) for tp, t, m in entries if tp == "/daemon/rates"]
    started = next(t for tp, t, m in entries if tp == "/daemon/phase" and m["phase"] == "started")
    switches = [t for tp, t, m in entries if tp == "/daemon/switch"]
    assert rates[0][0] == started and switches
    for t, m in rates:
        assert m["total_per_s"] == pytest.approx(sum(m["rates_per_s"]))
        assert len(m["src"]) == len(m["dst"]) == len(m["rates_per_s"])
    # every switch changes X, so new rates follow within a pass; and only changes are recorded
    for t in switches:
        assert any(t <= tr <= t + 10_000 for tr, _ in rates), t
    assert all(a["rates_per_s"] != b["rates_per_s"] for (_, a), (_, b) in zip(rates, rates[1:]))


def test_the_daemon_records_link_statistics_every_second(sim_run):
    _, entries = sim_run
    links = [(t, m) for tp, t, m in entries if tp == "/daemon/link_stats"]
    assert len(links) >= 19
    assert all(abs((b - a) - 1_000_000) <= 10_000 for (a, _), (b, _) in zip(links, links[1:]))
    for t, m in links[1:]:
        assert m["mocap_hz"] == pytest.approx(120.0, rel=0.05)        # the mission's rate_hz
        assert m["tx_failures"] == 0 and m["mav_bad_crc"] == 0
    # the byte counts are the bytes the HIL saw cross the station's serial line
    t, last = links[-1]
    uart = [(tt, m) for tp, tt, m in entries if tp == "/uart" and m["node"] == "station"]
    tx = sum(len(m["data"]) // 2 for tt, m in uart if m["direction"] == "host_tx" and tt <= t)
    rx = sum(len(m["data"]) // 2 for tt, m in uart if m["direction"] == "host_rx" and tt <= t)
    assert (last["bytes_out"], last["bytes_in"]) == (tx, rx)
    assert last["frames_out"] > last["mav_frames_in"] > 0


# --- .tlog -------------------------------------------------------------------------------

def test_the_radio_tlog_reads_back_with_pymavlink(sim_run):
    """Both directions, whole frames, timestamps the simulated clock from the fixed epoch:
    each telemetry message is at the same instant as in the MCAP's /station/rx."""
    log, entries = sim_run
    path = tlog_path(log)
    assert path.name == "run.radio0.tlog"
    frames = read_tlog(path)
    types = {}
    for t, m in frames:
        types.setdefault((m.get_type(), m.get_srcSystem()), []).append(t)
    assert "BAD_DATA" not in {k for k, _ in types}
    assert {("HEARTBEAT", 255), ("FLOTILLA_POSE_RELAY", 255), ("COMMAND_INT", 255)} <= set(types)
    for sysid in (1, 2, 3, 4):
        assert {("HEARTBEAT", sysid), ("COMMAND_ACK", sysid), ("FLOTILLA_BOAT_STATUS", sysid)} <= set(types)
    stamps = [t for t, _ in frames]
    assert stamps == sorted(stamps) and SIGNING_EPOCH_S <= stamps[0] < stamps[-1] <= SIGNING_EPOCH_S + 40
    rx = [(us, m["boat"]) for tp, us, m in entries if tp == "/station/rx" and m["message"] == "COMMAND_ACK"]
    acks = [(round((t - SIGNING_EPOCH_S) * 1e6), m.get_srcSystem()) for t, m in frames
            if m.get_type() == "COMMAND_ACK"]
    assert len(rx) >= 8 and all(abs(a[0] - b[0]) <= 1 and a[1] == b[1] for a, b in zip(acks, rx))
    assert len(acks) == len(rx)
    # mavlogdump (pymavlink's default dialect knows HEARTBEAT and COMMAND_ACK) reads it too
    dump = subprocess.run([sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"),
                           "--format", "json", "--types", "COMMAND_ACK", str(path)],
                          env=dict(os.environ, MAVLINK20="1"), capture_output=True, text=True,
                          timeout=120)
    got = [json.loads(line) for line in dump.stdout.splitlines() if line.startswith("{")]
    assert [round((g["meta"]["timestamp"] - SIGNING_EPOCH_S) * 100) for g in got] == \
        [round(us / 1e4) for us, _ in rx]


def test_tlog_cuts_radio_payloads_into_whole_frames(tmp_path):
    """A frame split over two XBee payloads is written once, whole, when its last byte came;
    noise before a frame start is left out; each radio has its own partial frame."""
    from drivers.mavlink import messages as P
    from drivers.mavlink.link import MavlinkEndpoint

    now = [1_700_000_000.0]
    w = TlogWriter(tmp_path / "x.tlog", lambda: now[0])
    boat = MavlinkEndpoint(3, 1, clock=lambda: now[0])
    hb = boat.encode(P.gcs_heartbeat())
    w.rx(0xA, b"\x55\x00" + hb[:7])
    w.rx(0xB, hb[:4])
    now[0] += 0.25
    w.rx(0xA, hb[7:] + hb[:3])
    w.rx(0xB, hb[4:])
    w.tx(hb)
    w.close()
    frames = read_tlog(tmp_path / "x.tlog")
    assert [(t, m.get_type()) for t, m in frames] == [(1_700_000_000.25, "HEARTBEAT")] * 3
    assert (w.frames_in, w.frames_out, w.skipped_bytes) == (2, 1, 2)
    raw = (tmp_path / "x.tlog").read_bytes()
    assert raw[:8] == int(1_700_000_000.25e6).to_bytes(8, "big") and raw[8:8 + len(hb)] == hb


# --- hardware path -------------------------------------------------------------------------

from test_daemon_hardware import tank_hil  # noqa: E402,F401  (the wall-clock HIL behind a pty)


def test_a_hardware_run_streams_its_record_and_tlog_on_unix_time(tank_hil, tmp_path, capsys):
    """`flotilla run` without --sim against the wall-clock HIL: the .tlog is stamped with
    Unix time, /daemon/clock ties the record's clock to it, and the link statistics count
    what came through the pty."""
    import time

    mission, key, world = tank_hil
    log = tmp_path / "hw.mcap"
    t0 = time.time()
    rc = main(["run", str(mission), "--key", str(key), "--duration", "3", "--seed", "1",
               "--log", str(log), "--json"])
    t1 = time.time()
    assert rc == 0, capsys.readouterr().err
    entries = read_mcap(log)
    (clock,) = [(t, m["unix_s"]) for tp, t, m in entries if tp == "/daemon/clock"]
    assert t0 <= clock[1] <= t1
    links = [m for tp, _, m in entries if tp == "/daemon/link_stats"]
    assert len(links) >= 3 and links[-1]["bytes_in"] > 0 and links[-1]["mocap_frames"] > 100
    frames = read_tlog(tlog_path(log))
    assert t0 <= frames[0][0] and frames[-1][0] <= t1
    acks = [t for t, m in frames if m.get_type() == "COMMAND_ACK"]
    rx = [t for tp, t, m in entries if tp == "/station/rx" and m["message"] == "COMMAND_ACK"]
    assert len(acks) == len(rx) >= 8
    origin = clock[1] - clock[0] / 1e6           # Unix time at record time 0
    assert all(abs((a - origin) - r / 1e6) < 0.02 for a, r in zip(acks, rx))


def test_without_flush_on_add_only_poll_writes_a_chunk(tmp_path):
    """The hardware daemon's record: entries never flush (a pass is not held up in its
    middle); the poll at the end of the pass does, on the same 50 ms rule."""
    rec = StreamingRecord(str(tmp_path / "p.mcap"), flush_on_add=False)
    for k in range(20):
        rec.add("/x", k * 10_000, k=k)
    assert rec.chunks == 0
    rec.poll(190_000)
    assert rec.chunks == 1
    rec.add("/x", 200_000, k=20)
    rec.poll(200_000)                      # not 50 ms since the last flush yet
    assert rec.chunks == 1
    rec.poll(240_000)
    assert rec.chunks == 2
    rec.close()
    assert [m["k"] for _, _, m in read_mcap(tmp_path / "p.mcap")] == list(range(21))
