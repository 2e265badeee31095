"""Mocap frame in to pose-relay bytes on the serial port: the daemon's hardware path, wall clock.

``flotilla run MISSION`` without ``--sim`` (``ground_station.daemon.hardware.run_hardware``)
runs unchanged against the wall-clock HIL (``hil_tests.wallclock``,
``external_station=True``, as tests/test_daemon_hardware.py does): the virtual
OptiTrack sends NatNet 4.1 frames over UDP on loopback, the daemon reads them with
the real client, and writes its FLOTILLA_POSE_RELAY broadcasts with pyserial to
the station XBee's pty, whose other end is the virtual module. Four timestamps
(``time.monotonic``, one clock for every thread):

* **sent**: the virtual NatNet server sends frame n (its ``send_frame``);
* **taken**: the daemon's pass takes frame n from its mocap source (the station's
  ``mocap.poll``, wrapped here; the daemon's code is not changed);
* **written**: the daemon hands a relay carrying the newest frame it has taken to
  its serial port (the station's ``ser.write``, wrapped);
* **on pty**: the virtual module has read that relay's XBee frame from the pty
  master (the chunk that completed the frame: an upper bound on its first byte).

A relay goes out every 1 / ``radio.pose_rate_hz`` (50 ms), carrying the newest
frame, so the latency of interest is per relay: sent -> on pty (end to end),
split into sent -> taken (UDP plus the wait for the daemon's next pass, which
polls every ``step_s``) and taken -> on pty (the pass's own work, the write and
the pty). The HIL runs in a thread of the same process (as in
tests/test_daemon_hardware.py), so the daemon shares the interpreter lock
with the simulated tank: the wall-clock figures are an upper bound on a
daemon with a machine of its own; the pass's CPU time is not. Target (issue 9): end to end <= 2 ms p99. Run at the daemon's default
10 ms step and at 1 ms (``run_hardware(step_s=...)``), so the pass's polling
period and its work show apart. The load average is printed: on a shared
machine preemption lands in the tail.

``--processes`` adds a row for ``flotilla run --processes``: its supervisor
(``ground_station.daemon.components.supervise``) starts the mocap bridge, the
radio bridge, the allocation and the recorder as child processes on loopback
Zenoh; the mocap and radio children run through this script
(``--child-probe``, which wraps their ``step`` and their port as above and
writes the timestamps to a file when the child ends). Six timestamps per
relay: sent; taken by the mocap bridge from NatNet; put on the bus; taken
by the radio bridge from its subscriber; written; on the pty. The relay is
matched to its frame by the frame number it carries (decoded on the pty
side). ``--only-processes`` runs only that row; ``--rounds N`` repeats all.

    .venv/bin/python bench/daemon_latency.py [--seconds 20] [--steps-ms 10,1] [--processes]
"""

import argparse
import multiprocessing
import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import free_loopback_endpoint  # noqa: E402
import ground_station.daemon.hardware as hw  # noqa: E402
from ground_station.daemon.station import DaemonStation  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.daemon.tlog import tlog_path  # noqa: E402
from ground_station.recorder import StreamingRecord  # noqa: E402
from hil_tests.wallclock import WallClockWorld  # noqa: E402

TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
POSE_RELAY_ID = (44660).to_bytes(3, "little")     # FLOTILLA_POSE_RELAY msgid in a MAVLink 2 header
TARGET_MS = 2.0


class _Probe:
    """The four timestamp logs, filled from the server thread, the daemon and the module thread."""

    def __init__(self):
        self.sent = {}          # frame number -> s (send_frame called: before the frame is packed)
        self.sendto = {}        # frame number -> s (just before its datagram's sendto)
        self.sending = None     # the frame number send_frame is sending
        self.taken = {}         # frame number -> s (first time the daemon took it)
        self.last_taken = None
        self.written = []       # (s, frame number carried)
        self.write_done = []    # s when each relay's write returned (the bytes in the pty)
        self.to_write_cpu = []  # ms of the pass's CPU time from its start to the relay's write
        self.read_cpu = {}      # frame number -> thread time (ns) when the poll that read it began
        self.datagram_cpu = []  # ms of thread time from reading the relay's datagram to its write
        self.pass_cpu0 = 0
        self.pass_t0 = 0.0      # monotonic s when the current pass began
        self.pass_of_write = []  # pass_t0 of each relay write
        self.on_pty = []        # s
        self.on_pty_frame = []  # the mocap frame number (mod 65536) each relay on the pty carries


class _TimedSerial:
    """The station's serial port, timestamping each write that carries a pose relay."""

    def __init__(self, ser, probe, carried):
        self._ser, self._probe, self._carried = ser, probe, carried

    def write(self, data):
        if POSE_RELAY_ID in bytes(data):
            c, carried = time.thread_time_ns(), self._carried()
            self._probe.written.append((time.monotonic(), carried))
            self._probe.pass_of_write.append(self._probe.pass_t0)
            self._probe.to_write_cpu.append((c - self._probe.pass_cpu0) / 1e6)
            c0 = self._probe.read_cpu.pop(carried, None)
            self._probe.datagram_cpu.append(float("nan") if c0 is None else (c - c0) / 1e6)
            n = self._ser.write(data)
            self._probe.write_done.append(time.monotonic())
            return n
        return self._ser.write(data)

    def __getattr__(self, name):
        return getattr(self._ser, name)


class _TimedMocap:
    """The station's mocap source, timestamping each frame as the daemon's pass takes it."""

    def __init__(self, src, probe):
        self._src, self._probe = src, probe

    def poll(self, timeout_s=0.1):
        frame = self._src.poll(timeout_s)
        if frame is not None:
            self._probe.taken.setdefault(frame.frame_number, time.monotonic())
            self._probe.last_taken = frame.frame_number
        return frame

    def __getattr__(self, name):
        return getattr(self._src, name)


def _relay_parser():
    from drivers.mavlink import dialect

    return dialect().MAVLink(None)


def _relay_frame(mav, payload):
    """The ``frame`` field of the FLOTILLA_POSE_RELAY in one XBee payload (None: not one)."""
    for msg in mav.parse_buffer(bytes(payload)) or ():
        if msg.get_type() == "FLOTILLA_POSE_RELAY":
            return int(msg.frame)
    return None


def _instrument_world(world, probe):
    server = world.publisher.server
    send = server.send_frame

    def send_frame(*args, **kw):
        probe.sent[kw["frame_number"]] = probe.sendto[kw["frame_number"]] = time.monotonic()
        probe.sending = kw["frame_number"]
        return send(*args, **kw)

    reply = server._reply

    def timed_reply(packet, addr):      # unicast: the datagram's sendto, after the packing
        if probe.sending is not None:
            probe.sendto[probe.sending] = time.monotonic()
            probe.sending = None
        return reply(packet, addr)

    server.send_frame = send_frame
    server._reply = timed_reply
    core = world.station_module.core
    handle = core.handle

    mav = _relay_parser()

    def handle_frame(frame):
        reply, job = handle(frame)
        if job is not None and POSE_RELAY_ID in bytes(job.payload[7:10]):
            t = time.monotonic()
            probe.on_pty.append(t)
            probe.on_pty_frame.append(_relay_frame(mav, job.payload))
        return reply, job

    core.handle = handle_frame


class _HilThread:
    """The wall-clock HIL stepped in a thread of this process (it shares the interpreter
    lock with the daemon, as in tests/test_daemon_hardware.py)."""

    def __init__(self, seed):
        self.world = WallClockWorld(load_mission(TANK), seed=seed, free_ports=True,
                                    external_station=True, transport="unicast")
        self.probe = _Probe()
        _instrument_world(self.world, self.probe)
        self.port, self.command_port = self.world.station_module.port, self.world.publisher.command_port
        self.key = self.world.key
        self._done = threading.Event()
        self._th = threading.Thread(target=_step_world, args=(self.world, self._done.is_set),
                                    daemon=True)
        self._th.start()

    def finish(self):
        """Stop the world; returns (probe, HIL step overruns)."""
        self._done.set()
        self._th.join(timeout=10)
        overruns = self.world.pacer.overruns if self.world.pacer else 0
        self.world.shutdown()
        return self.probe, overruns


def _step_world(world, stopped):
    world.start()
    k = 0
    while not stopped():
        world.pacer.wait(k)
        world.step()
        k += 1


def _hil_child(conn, seed):
    world = WallClockWorld(load_mission(TANK), seed=seed, free_ports=True, external_station=True,
                           transport="unicast")
    probe = _Probe()
    _instrument_world(world, probe)
    import gc
    pauses, t0 = [], {}

    def gc_watch(phase, info):          # the HIL's own collections: a long one stops its frames
        if phase == "start":
            t0["t"] = time.monotonic()
        elif "t" in t0:
            pauses.append((time.monotonic() - t0.pop("t")) * 1e3)

    gc.callbacks.append(gc_watch)
    conn.send((world.station_module.port, world.publisher.command_port, world.key))
    _step_world(world, conn.poll)
    conn.recv()
    gc.callbacks.remove(gc_watch)
    overruns = world.pacer.overruns if world.pacer else 0
    world.shutdown()
    conn.send((probe.sent, probe.sendto, probe.on_pty, probe.on_pty_frame, overruns,
               max(pauses, default=0.0)))
    conn.close()


class _HilProcess:
    """The same world in a child process (forked): the daemon has this interpreter to
    itself, as on a station computer; ``time.monotonic`` is one clock for both."""

    def __init__(self, seed):
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_hil_child, args=(child, seed), daemon=True)
        self._proc.start()
        self.port, self.command_port, self.key = self._conn.recv()

    def finish(self):
        self._conn.send("stop")
        sent, sendto, on_pty, on_pty_frame, overruns, self.gc_max_ms = self._conn.recv()
        self._proc.join(timeout=10)
        probe = _Probe()
        probe.sent, probe.sendto, probe.on_pty, probe.on_pty_frame = sent, sendto, on_pty, on_pty_frame
        return probe, overruns


# --- where the CPU of a relaying pass goes (--stages) ------------------------------------

# (module, class or None for a module function, attribute, label): the steps of the path from
# the NatNet datagram to the pty write, and what follows the write in the same pass
STAGES = (
    ("ground_station.daemon.links", "ReconnectingMocap", "_on_readable", "natnet read + parse"),
    ("drivers.natnet.client", "NatNetClient", "_drain_one", "  recvfrom"),
    ("drivers.natnet.client", "NatNetClient", "_handle", "  NatNet parse"),
    ("drivers.mocap.natnet", None, "frame_to_tank", "  to tank frame"),
    ("ground_station.daemon.supervisor", "_Wake", "data", "  wake the loop"),
    ("ground_station.daemon.components.lockstep_bus", "LockstepBus", "step", "in-process bus hops"),
    ("ground_station.daemon.components.mocap_bridge", "MocapBridge", "step", "mocap bridge"),
    ("ground_station.daemon.radio_bridge", "RadioBridge", "_read", "serial read"),
    ("ground_station.daemon.module_check", "ModuleCheck", "step", "module check"),
    ("ground_station.daemon.radio_bridge", "RadioBridge", "_mocap", "take the frame"),
    ("ground_station.recorder", "StreamingRecord", "add", "record entries"),
    ("drivers.mavlink.messages", None, "pose_relay_messages", "relay message"),
    ("drivers.mavlink.messages", None, "pose_relay_payloads", "relay message"),
    ("drivers.mavlink.link", "MavlinkEndpoint", "encode", "MAVLink encode + sign"),
    ("drivers.mavlink.link", "MavlinkEndpoint", "encode_payload", "MAVLink encode + sign"),
    ("ground_station.daemon.radio_bridge", None, "tx_frame_data", "XBee TX frame data"),
    ("drivers.xbee.frames", None, "encode_frame", "XBee API frame"),
    ("ground_station.daemon.links", "ReconnectingSerial", "write", "serial write"),
    ("ground_station.daemon.tlog", "TlogWriter", "tx", ".tlog"),
    ("ground_station.daemon.components.radio", "RadioComponent", "tick", "radio tick"),
    ("ground_station.daemon.components.allocation", "AllocationComponent", "step", "allocation"),
    ("ground_station.daemon.recording", "DaemonRecording", "tick", "recording tick"),
)


class _Stages:
    """Thread time (inclusive) of each stage of the relaying passes; ``natnet read + parse``
    is what the loop's socket reader spent since the pass before (the frames this pass takes)."""

    def __init__(self):
        self.now = {}
        self.passes = []          # {label: ms} of each relaying pass
        self._undo = []

    def install(self):
        import importlib

        for mod_name, cls_name, attr, label in STAGES:
            try:
                mod = importlib.import_module(mod_name)
                owner = getattr(mod, cls_name) if cls_name else mod
                real = getattr(owner, attr)
            except (ImportError, AttributeError):
                continue                          # a stage this code does not have
            if isinstance(real, staticmethod):
                continue
            self._undo.append((owner, attr, owner.__dict__[attr]))
            setattr(owner, attr, self._wrap(real, label))

    def _wrap(self, real, label):
        now = self.now

        def timed(*a, **kw):
            c0 = time.thread_time_ns()
            try:
                return real(*a, **kw)
            finally:
                now[label] = now.get(label, 0) + time.thread_time_ns() - c0
        return timed

    def end_pass(self, relayed):
        if relayed:
            self.passes.append({k: v / 1e6 for k, v in self.now.items()})
        self.now.clear()

    def uninstall(self):
        while self._undo:
            owner, attr, real = self._undo.pop()
            setattr(owner, attr, real)

    def table(self):
        labels = list(dict.fromkeys(s[3] for s in STAGES))
        rows = []
        for label in labels:
            v = np.array([p.get(label, 0.0) for p in self.passes])
            if v.size and v.max() > 0:
                rows.append((label, float(np.mean(v)), float(np.percentile(v, 50)),
                             float(np.percentile(v, 99))))
        return rows


def _mission_here(tmp, world):
    """The tank mission naming this world's pty, NatNet command port and a free bus port."""
    text = TANK.read_text()
    text = text.replace("port: /dev/ttyUSB0", f"port: {world.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.command_port}")
    text += f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n"   # not the default 7447
    path = tmp / "tank_here.yaml"
    path.write_text(text)
    return path


def measure(seconds, step_s, seed=3, hil="process", stages=None):
    """One hardware-path run of ``seconds`` against a fresh wall-clock HIL; latencies in ms.
    ``stages``: a :class:`_Stages` to fill (the CPU of each stage of the relaying passes)."""
    world = (_HilProcess if hil == "process" else _HilThread)(seed)
    probe = _Probe()             # the daemon's side: taken, written
    tmp = Path(tempfile.mkdtemp(prefix="flotilla-latency-"))
    mission = load_mission(_mission_here(tmp, world))
    real_step = DaemonStation.step
    pass_cpu = []

    def timed_step(self):
        # the station's own port and mocap source, whatever the hardware path wraps them in
        if not isinstance(self.radio.ser, _TimedSerial):
            radio = self.radio        # the relay carries the newest frame the radio bridge took
            radio.ser = _TimedSerial(radio.ser, probe, lambda: radio.mocap_frame)
            self.mocap_bridge.source = _TimedMocap(self.mocap_bridge.source, probe)
        n, c0 = len(probe.written), time.thread_time_ns()
        probe.pass_cpu0, probe.pass_t0 = c0, time.monotonic()
        real_step(self)
        if len(probe.written) > n:                       # a pass that relayed
            pass_cpu.append((time.thread_time_ns() - c0) / 1e6)
        if stages is not None:
            stages.end_pass(len(probe.written) > n)

    DaemonStation.step = timed_step
    from drivers.mocap.natnet import NatNetSource
    real_poll = NatNetSource.poll

    def timed_poll(self, timeout_s=0.1):
        c0 = time.thread_time_ns()
        frame = real_poll(self, timeout_s)
        if frame is not None:
            probe.read_cpu[frame.frame_number] = c0
            read_at[frame.frame_number] = time.monotonic()
        return frame

    NatNetSource.poll = timed_poll
    import gc
    gc_log, gc_t0, gc_at, read_at = [], {}, [], {}

    def gc_watch(phase, info):          # the collector's pauses in the daemon's process
        if phase == "start":
            gc_t0["t"] = time.thread_time()
            gc_at.append(time.monotonic())
        elif "t" in gc_t0:
            gc_log.append((info["generation"], (time.thread_time() - gc_t0.pop("t")) * 1e3))

    gc.callbacks.append(gc_watch)
    if stages is not None:
        stages.install()
    # recorded as `flotilla run` records: streamed to an MCAP (50 ms chunks) and a .tlog
    record = StreamingRecord(str(tmp / "run.mcap"), names={b.system_id: b.name for b in mission.boats},
                             keep=False, flush_on_add=False)
    try:
        cpu0, wall0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        sup = hw.run_hardware(mission, record, key=world.key, seed=seed, duration_s=seconds,
                              step_s=step_s, tlog=tlog_path(str(tmp / "run.mcap")))
    finally:
        cpu1, wall1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        DaemonStation.step = real_step
        NatNetSource.poll = real_poll
        gc.callbacks.remove(gc_watch)
        if stages is not None:
            stages.uninstall()
        record.close()
        hil_probe, overruns = world.finish()
    time.sleep(0.05)
    sent, on_pty = hil_probe.sent, hil_probe.on_pty
    sendto = hil_probe.sendto
    n = min(len(probe.written), len(on_pty), len(probe.write_done))
    rows, fresh, last = [], [], None
    for (t_w, frame), t_d, t_p in zip(probe.written[:n], probe.write_done[:n], on_pty[:n]):
        new = frame is not None and (last is None or frame != last)
        last = frame if frame is not None else last
        if frame is None or frame not in sent:
            continue
        rows.append((sent[frame], probe.taken[frame], t_w, t_p, sendto.get(frame, sent[frame]), t_d))
        fresh.append(new)
    a = np.array(rows) * 1e3
    fresh = np.array(fresh, dtype=bool)
    return {"step_ms": step_s * 1e3, "relays": len(rows), "written": len(probe.written),
            "on_pty": len(on_pty), "frames_sent": len(sent), "frames_taken": len(probe.taken),
            # the target's figure: the frame's datagram sent -> the relay's write returned (its
            # bytes in the pty), for each relay carrying a frame no relay carried before
            "in_out": (a[:, 5] - a[:, 4])[fresh], "stale_relays": int((~fresh).sum()),
            "hil_gc_max_ms": getattr(world, "gc_max_ms", None),
            "end_to_end": a[:, 3] - a[:, 0], "wait": a[:, 1] - a[:, 0], "work": a[:, 3] - a[:, 1],
            "write_to_pty": a[:, 3] - a[:, 2], "pass_cpu": np.array(pass_cpu),
            "to_write_cpu": np.array(probe.to_write_cpu),
            "datagram_cpu": np.array(probe.datagram_cpu),
            "gc": gc_log,
            # relays with a collection in their pass before their write, and between the
            # reading of their datagram and their write (which may span passes: a relay
            # that waited its grace for a frame)
            "gc_in_pass": sum(1 for (t_w, _), t_p in zip(probe.written, probe.pass_of_write)
                              if any(t_p <= t <= t_w for t in gc_at)),
            "gc_in_path": sum(1 for t_w, f in probe.written if f in read_at
                              and any(read_at[f] <= t <= t_w for t in gc_at)),
            "acked": sup.daemon.cmds.stats.acked, "hil_overruns": overruns,
            "woken": sup.wake.by_data if hasattr(sup, "wake") else 0,
            # this process's CPU (user + system) per second of the run: the daemon's alone
            # when the HIL is a child process
            "cpu_pct": 100 * ((cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime))
            / (wall1 - wall0)}


# --- the components as processes (`flotilla run --processes`) --------------------------------

def _child_probe(out, argv):
    """A ``flotilla component`` child with the probe's timestamps: the supervisor runs this in
    place of ``python -m ground_station.cli component ...`` (:class:`_ProbedSupervisor`); the
    component's code is not changed. Writes what it saw to ``out`` (JSON) when it ends."""
    import json

    from ground_station.cli import main as cli_main
    from ground_station.daemon.components.mocap_bridge import MocapBridge
    from ground_station.daemon.components.radio import RadioComponent

    probe, pass_cpu, cpu, put = _Probe(), [], [], {}
    if argv[1] == "radio":
        real = RadioComponent.step

        def step(self):
            if not isinstance(self.ser, _TimedSerial):
                self.ser = _TimedSerial(self.ser, probe, lambda: self.mocap_frame)
                self.mocap = _TimedMocap(self.mocap, probe)   # its bus subscriber's frames
            n, c0 = len(probe.written), time.thread_time_ns()
            probe.pass_cpu0 = c0
            real(self)
            if len(probe.written) > n:
                pass_cpu.append((time.thread_time_ns() - c0) / 1e6)
                cpu.append((time.monotonic(), time.process_time()))

        RadioComponent.step = step
    elif argv[1] == "mocap":
        real = MocapBridge.step

        def step(self):
            if not isinstance(self.source, _TimedMocap):
                self.source = _TimedMocap(self.source, probe)  # frames from the NatNet client
                publish = self.pub.put

                def timed_put(msg):
                    publish(msg)
                    put[msg.frame_number] = time.monotonic()

                self.pub.put = timed_put
            n, c0 = len(probe.taken), time.thread_time_ns()
            real(self)
            if len(probe.taken) > n:
                pass_cpu.append((time.thread_time_ns() - c0) / 1e6)
                cpu.append((time.monotonic(), time.process_time()))

        MocapBridge.step = step
    try:
        return cli_main(argv)
    finally:
        with open(out, "w") as fh:
            json.dump({"taken": probe.taken, "written": probe.written, "put": put,
                       "write_done": probe.write_done,
                       "to_write_cpu": probe.to_write_cpu, "pass_cpu": pass_cpu,
                       "cpu": [cpu[0], cpu[-1]] if cpu else []}, fh)


def _read_child(path):
    import json

    with open(path) as fh:
        d = json.load(fh)
    d["taken"] = {int(k): v for k, v in d["taken"].items()}
    d["put"] = {int(k): v for k, v in d["put"].items()}
    return d


def _cpu_pct(d):
    if len(d["cpu"]) < 2:
        return float("nan")
    (t0, c0), (t1, c1) = d["cpu"]
    return 100 * (c1 - c0) / (t1 - t0) if t1 > t0 else float("nan")


def measure_processes(seconds, seed=3):
    """``flotilla run --processes``'s supervisor (mocap bridge, radio bridge, allocation,
    recorder: four child processes on loopback Zenoh) against the wall-clock HIL in a child
    process; the mocap and radio children carry the probe. Latencies per relay, ms."""
    from drivers.bus import bus_config_from_mission
    from ground_station.daemon.components.supervise import Supervisor

    class _ProbedSupervisor(Supervisor):
        def argv(self, name):
            a = super().argv(name)
            if name == "mocap" or name in self.radios:
                assert a[1:3] == ["-m", "ground_station.cli"], a
                a[1:3] = [str(Path(__file__).resolve()), "--child-probe", str(tmp / f"{name}.probe")]
            return a

    world = _HilProcess(seed)
    tmp = Path(tempfile.mkdtemp(prefix="flotilla-latency-"))
    path = _mission_here(tmp, world)
    mission = load_mission(path)
    key = tmp / "fleet.key"
    key.write_bytes(world.key)
    key.chmod(0o600)
    sup = _ProbedSupervisor(path, mission, bus_config_from_mission(mission), tmp / "run.mcap",
                            key=key, seed=seed, duration_s=seconds, ready_timeout_s=60.0)
    try:
        with sup:
            sup.wait(limit_s=seconds + 120.0)
    finally:
        hil_probe, overruns = world.finish()
    mocap, radio = _read_child(tmp / "mocap.probe"), _read_child(tmp / "radio.probe")
    sent = hil_probe.sent
    full = {f & 0xFFFF: f for f in sent}              # the relay carries frame mod 65536
    written, done = {}, {}
    for (t_w, f), t_d in zip(radio["written"], radio["write_done"]):
        if f is not None:
            written.setdefault(f, t_w)                # a relay's first write
            done.setdefault(f, t_d)
    rows = []
    for t_p, f16 in zip(hil_probe.on_pty, hil_probe.on_pty_frame):
        f = full.get(f16)
        marks = [sent.get(f), mocap["taken"].get(f), mocap["put"].get(f), radio["taken"].get(f),
                 written.get(f), t_p]
        if f is not None and None not in marks:
            rows.append(marks + [hil_probe.sendto.get(f, marks[0]), done[f]])
    a = np.array(rows) * 1e3
    return {"relays": len(rows), "written": len(radio["written"]), "on_pty": len(hil_probe.on_pty),
            "frames_sent": len(sent), "frames_taken": len(radio["taken"]),
            "in_out": a[:, 7] - a[:, 6],
            "end_to_end": a[:, 5] - a[:, 0], "natnet": a[:, 1] - a[:, 0],
            "bridge": a[:, 2] - a[:, 1], "hop": a[:, 3] - a[:, 2], "radio": a[:, 4] - a[:, 3],
            "write_to_pty": a[:, 5] - a[:, 4],
            "to_write_cpu": np.array(radio["to_write_cpu"]), "radio_pass_cpu": np.array(radio["pass_cpu"]),
            "mocap_pass_cpu": np.array(mocap["pass_cpu"]), "radio_cpu_pct": _cpu_pct(radio),
            "mocap_cpu_pct": _cpu_pct(mocap), "hil_overruns": overruns}


def _print_processes(r):
    p = lambda v, q: float(np.percentile(v, q))  # noqa: E731
    e, io = r["end_to_end"], r["in_out"]
    print(f"processes: {r['relays']} relays; in->out p50 {p(io, 50):.2f} p99 {p(io, 99):.2f} "
          f"max {io.max():.2f} ms, {100 * float(np.mean(io <= TARGET_MS)):.1f}% within "
          f"{TARGET_MS:g} ms; end to end p50 {p(e, 50):.2f} p99 {p(e, 99):.2f} "
          f"max {e.max():.2f} ms, {100 * float(np.mean(e <= TARGET_MS)):.1f}% within {TARGET_MS:g} ms; "
          f"load {os.getloadavg()[0]:.1f}")
    for name, what in (("natnet", "sent -> the mocap bridge took it"),
                       ("bridge", "took -> put on the bus"),
                       ("hop", "put -> the radio bridge took it (Zenoh, loopback)"),
                       ("radio", "took -> the relay's write"), ("write_to_pty", "write -> on the pty")):
        v = r[name]
        print(f"  {what:<52} p50 {p(v, 50):7.2f}  p99 {p(v, 99):7.2f}")
    print(f"  CPU (thread time): mocap bridge pass p50 {p(r['mocap_pass_cpu'], 50):.2f} "
          f"p99 {p(r['mocap_pass_cpu'], 99):.2f}; radio relaying pass p50 "
          f"{p(r['radio_pass_cpu'], 50):.2f} p99 {p(r['radio_pass_cpu'], 99):.2f}, to the write p99 "
          f"{p(r['to_write_cpu'], 99):.2f} ms; process CPU mocap {r['mocap_cpu_pct']:.1f} %, "
          f"radio {r['radio_cpu_pct']:.1f} %")
    print(f"  {r['frames_sent']} frames sent, {r['frames_taken']} taken by the radio bridge, "
          f"{r['written']} relays written, {r['on_pty']} on the pty; HIL step overruns "
          f"{r['hil_overruns']}", flush=True)


def _one_process_rows(a):
    print("ms per relay: in->out (the target's figure) = the NatNet frame's datagram sent "
          "(sendto, after packing) -> the write of the relay carrying it returned (the bytes in "
          "the pty, readable at its other end), over the relays carrying a frame no relay carried "
          "before; stale = relays that carried the same frame as the one before (no new frame came: "
          "the HIL sent none); end to end = send_frame called -> relay read by the HIL's module "
          "(an upper bound: the HIL's packing and its module thread's wake-up in); wait = sent -> taken by "
          "the daemon's pass; work = taken -> on the pty; pass CPU = the relaying pass's own CPU time "
          "(thread time: free of preemption); to write = that CPU time from the pass's start to the relay's "
          "write; datagram CPU = thread time from the start of reading the relay's NatNet datagram to "
          "the write (the parse, the loop's wake-up, the pass); <=2ms = share of relays within the target; woken = passes run because a link had data; "
          "CPU % = this process's CPU per second of the run (the daemon's alone with --hil process)")
    print(f"{'HIL':>7} {'step ms':>7} {'relays':>6} {'in->out p50':>11} {'p99':>6} {'max':>6} "
          f"{'<=2ms':>6} {'stale':>5} {'e2e p50':>8} {'e2e p99':>8} {'e2e max':>8} "
          f"{'wait p50':>8} {'wait p99':>8} {'work p50':>8} {'work p99':>8} {'wr->pty p99':>11} "
          f"{'pass CPU p50':>12} {'p99':>6} {'to write p99':>12} {'dgram CPU p50':>13} {'p99':>6} {'<=2ms':>6} {'woken':>6} {'CPU %':>6} {'load':>5}")
    for hil in a.hil.split(","):
        for step in (float(s) for s in a.steps_ms.split(",")):
            stages = _Stages() if a.stages else None
            r = measure(a.seconds, step / 1e3, hil=hil, stages=stages)
            p = lambda v, q: float(np.percentile(v, q))  # noqa: E731
            q = lambda v, k: float(np.nanpercentile(v, k))  # noqa: E731
            io = r["in_out"]
            print(f"{hil:>7} {step:>7g} {r['relays']:>6d} {p(io, 50):>11.2f} {p(io, 99):>6.2f} "
                  f"{io.max():>6.2f} {100 * float(np.mean(io <= TARGET_MS)):>5.1f}% "
                  f"{r['stale_relays']:>5d} {p(r['end_to_end'], 50):>8.2f} "
                  f"{p(r['end_to_end'], 99):>8.2f} {r['end_to_end'].max():>8.2f} {p(r['wait'], 50):>8.2f} "
                  f"{p(r['wait'], 99):>8.2f} {p(r['work'], 50):>8.2f} {p(r['work'], 99):>8.2f} "
                  f"{p(r['write_to_pty'], 99):>11.2f} {p(r['pass_cpu'], 50):>12.2f} "
                  f"{p(r['pass_cpu'], 99):>6.2f} {p(r['to_write_cpu'], 99):>12.2f} "
                  f"{q(r['datagram_cpu'], 50):>13.2f} {q(r['datagram_cpu'], 99):>6.2f} "
                  f"{100 * float(np.mean(r['end_to_end'] <= TARGET_MS)):>5.1f}% {r['woken']:>6d} "
                  f"{r['cpu_pct']:>6.1f} "
                  f"{os.getloadavg()[0]:>5.1f}", flush=True)
            gcs = r["gc"]
            if gcs:
                by = {g: [d for gg, d in gcs if gg == g] for g in sorted({g for g, _ in gcs})}
                print("  garbage collections in the daemon's process (CPU ms): " + "; ".join(
                    f"generation {g}: {len(v)}, {np.median(v):.2f} ms median, {max(v):.2f} max"
                    for g, v in by.items())
                    + f"; relays with one in their pass before the write: {r['gc_in_pass']}, "
                    f"between their datagram and the write: {r['gc_in_path']}")
            if r["relays"] < 0.9 * r["written"]:
                print(f"  warning: only {r['relays']} of {r['written']} relays matched a sent frame")
            print(f"  {r['frames_sent']} frames sent, {r['frames_taken']} taken, {r['written']} relays "
                  f"written, {r['on_pty']} on the pty; HIL step overruns {r['hil_overruns']}"
                  + ("" if r["hil_gc_max_ms"] is None else
                     f"; the HIL's longest collection {r['hil_gc_max_ms']:.1f} ms"))
            if stages is not None:
                print(f"  CPU of the {len(stages.passes)} relaying passes by stage (thread time, ms; "
                      "inclusive: a stage's callees are in it too):")
                for label, mean, p50, p99 in stages.table():
                    print(f"    {label:<24} mean {mean:6.3f}  p50 {p50:6.3f}  p99 {p99:6.3f}")
                n = min(len(r["datagram_cpu"]), len(r["to_write_cpu"]))
                gap = r["datagram_cpu"][:n] - r["to_write_cpu"][:n]
                print(f"    datagram read to the pass's start (read, parse, the loop's wake-up): "
                      f"p50 {q(gap, 50):.3f}  p99 {q(gap, 99):.3f}")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--child-probe"]:
        return _child_probe(argv[1], argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="mission seconds per row (30)")
    ap.add_argument("--steps-ms", default="10", help="daemon timer periods to run, ms (10; e.g. 10,1)")
    ap.add_argument("--hil", default="process",
                    help="where the HIL runs: process (a child: the daemon has its interpreter to "
                         "itself), thread (shares it), or both: process,thread")
    ap.add_argument("--processes", action="store_true",
                    help="also run `flotilla run --processes` (the components as four child "
                         "processes on loopback Zenoh), after the one-process rows")
    ap.add_argument("--only-processes", action="store_true", help="only the --processes rows")
    ap.add_argument("--stages", action="store_true",
                    help="one-process rows: the CPU of each stage of the relaying passes (wrapped "
                         "functions add a little of their own)")
    ap.add_argument("--rounds", type=int, default=1, help="repeat everything this many times (1)")
    a = ap.parse_args(argv)
    print(f"tank experiment, 4 host boats, wall clock, NatNet unicast on loopback, station XBee on a pty; "
          f"{a.seconds:g} s per row; load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())
          + f" on {os.cpu_count()} cores")
    for hil in a.hil.split(","):
        if hil not in ("process", "thread"):
            ap.error(f"--hil: {hil!r} is not process or thread")
    for _ in range(a.rounds):
        if not a.only_processes:
            _one_process_rows(a)
        if a.processes or a.only_processes:
            _print_processes(measure_processes(a.seconds))
    print(f"target: in->out <= {TARGET_MS:g} ms p99")


if __name__ == "__main__":
    sys.exit(main())
