"""``flotilla run MISSION --sim``: the daemon on the lockstep HIL, a summary at the end."""

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..mission.loader import load_mission
from ..mission.simulation import AGENT_KINDS
from ..recorder import FLUSH_EVERY_S, HARDWARE_FLUSH_EVERY_S, StreamingRecord
from ..daemon.tlog import tlog_paths

NAME = "run"
HOLD_WARNINGS = False      # runs for hours: its warnings show as they come (held_warnings.py)
HELP = "run a mission: live stochastic allocation of the fleet (--sim: in the HIL harness)"
DESCRIPTION = """\
Run the ground-station daemon on a mission: motion-capture poses give each
boat's place, the fleet's counts X per task feed the model's rates
(a_ij = K[j,i] X_i - beta_ij X_i X_j, negative rates reversed), an exact
event-driven scheduler draws the switches, and each switch goes to the boat
as a go command with a command id, retried until the boat acknowledges it.

--sim puts the hardware-in-the-loop harness in place of the tank, OptiTrack
and the radios: a simulated tank, a virtual OptiTrack, a virtual 802.15.4
air with one XBee per boat, and the boats' real code (--agents: host
CPython, unix MicroPython, WebAssembly MicroPython, or the Arduino firmware
under simavr), all on one simulated clock, as fast as it goes. The mission
starts when every rigid body is seen and every boat is heard, runs
duration_s, then holds every boat. --seed replays the switching and the
simulation exactly.

While it runs, stderr shows the status: on a terminal a live table
(refreshed once a second of wall time, also in a fast --sim run) of the
counts per task against the target and the model's predicted band (the
exact stationary mean +-2 sd for the mission's K, beta, N), the switches,
each boat's state and pose age, and the link: mocap rate (a warning outside
80-120% of mocap.rate_hz), radio load (a warning above 70% of the UART's
baud/10 bytes per second), ACK latency (a warning above 200 ms) and lost
frames (mocap frame-counter gaps, TX status failures). When stderr is not a
terminal, or with --json, it prints plain lines instead (no escape codes):
when the mission starts and ends and every 10 s of wall time between.
--quiet prints no status.

At the end it prints switches (total and per boat), the final counts, the
time averaged and the predicted mean and variance per task and the link
statistics; --json prints one object with switches, switches_per_boat,
final_counts, time_average {task: {mean, variance}}, duration_s, wall_s,
log, commands, link {mocap_rate_hz, mocap_frames_lost, load_out, load_in,
tx_status_failed, ack_latency_s {n, mean, max}, warnings, ...} and predicted
{method, band, tasks {task: {mean, variance, band}}}. The whole run is
recorded as MCAP (--log, default runs/MISSION-UTCTIME.mcap).

Without --sim the daemon talks to the hardware the mission names: the
station's XBee on radio.port at radio.baud (pyserial), the Motive stream of
the mocap section (NatNet), on the wall clock; --key FILE gives the fleet's
32-byte signing key when radio.signing (the file must be mode 600). A
serial port that goes away (the USB adapter pulled out) or a Motive stream
that stops is reopened with backoff, one line on stderr per attempt; while
poses are stale no switch is drawn, and the boats stop on their own 3 s
after the last heartbeat. Ctrl-C or SIGTERM ends the mission early: every
boat is held, the summary printed and the log written. Under systemd
(config/flotilla.service, Type=notify) it sends READY=1 when the mission
starts and STATUS= lines; in a terminal nothing changes.
While it runs, `flotilla ctl` pauses the switching, holds, e-stops and
releases boats over the mission's bus (flotilla/SITE/ctl on the bus section;
a hardware run always serves it, a --sim run with --ctl). A --sim run goes
as fast as it can; --realtime paces its simulated clock to the wall clock
(--realtime 2: twice as fast), so that an operator acts on it as on a tank.
An operator request is applied at a lockstep step and recorded with that
step's simulated time (/daemon/operator); --replay-ctl LOG applies the
requests recorded in LOG at the same steps, so a run steered by hand
replays exactly with the same --seed (docs/daemon.md, "Operator control in
--sim").
A mission with several coordinator radios (a radios list, docs/missions.md)
runs one radio bridge per radio, each relaying, commanding and hearing only
its own boats, one .tlog each (LOG.radio0.tlog, LOG.radio1.tlog, ...) and
one link row each in the status; --sim builds one station XBee per radio on
its own 802.15.4 channel.
--processes runs each component (mocap bridge, radio bridge, allocation,
recorder) in its own child process on the mission's Zenoh bus instead of
all in this one (`flotilla component` runs one of them, on this host or
another; docs/daemon.md "Processes"); the allocation process answers
`flotilla ctl`, and switching: onboard works there too.

--dashboard serves a live page on http://127.0.0.1:8750/ (--dashboard-port P,
0 for a free port): the tank from above with the tasks, their capture
circles and the boats (heading, colour by state), the counts against the
target and the predicted band over time, the switch log, each boat's pose
age and link health, and the operator's buttons (pause, resume, hold,
release, and e-stop, one click, always on screen). The daemon prints the
page's address and a token at start; commands from the page need the token
(viewing does not). --foxglove serves the same run to Foxglove
(ws://127.0.0.1:8765, --foxglove-port P): poses as foxglove.FrameTransforms
and foxglove.PosesInFrame (the topics of the MCAP recording), the tasks as a
foxglove.SceneUpdate, the counts and the switches; open
config/foxglove_layout.json in Foxglove for the 3D and plot panels
(docs/dashboard.md). With either, a --sim run is paced at the wall clock
(as --realtime 1; --realtime X sets another factor), and its first Ctrl-C or
SIGTERM ends the mission early, as on hardware: every boat held.

--resume RUN.mcap (hardware runs) goes on from the record of a daemon that was
killed mid-mission (SIGKILL, a crash: the file reads up to its last whole
record, within 100 ms of the kill): each boat is sent to the task the killed
run had commanded it to (it may be in transit), the new command ids and MAVLink
signing timestamps continue above everything the killed run reserved (so no
boat takes a new command for an old one or drops the new station's frames,
even if the wall clock went back), and the mission runs the rest of its
duration_s with its recorded policy, on a generator of its own. The boats
stopped on their own meanwhile (no pose relay for 1 s, no heartbeat for 3 s)
and go on when they hear the station. A record of another mission (other
boats, tasks or radios) is refused in one line.

Exit status 0 when the mission ran (also after SIGTERM and a clean stop),
130 after Ctrl-C (SIGINT) and a clean stop, 2 for bad input or a fleet that
is not ready (one line names each problem), 1 otherwise.

Examples:
  flotilla run config/missions/tank_experiment.yaml --sim
  flotilla run config/missions/tank_experiment.yaml --sim --agents micropython --seed 3 --json
  flotilla run config/missions/tank_experiment.yaml --sim --log runs/trial1.mcap
  flotilla run config/missions/tank_experiment.yaml --sim --quiet > summary.txt
  flotilla run config/missions/tank_experiment.yaml --sim --ctl --realtime --log runs/a.mcap
      (and, from another terminal: flotilla ctl estop all --mission config/missions/tank_experiment.yaml)
  flotilla run config/missions/tank_experiment.yaml --sim --replay-ctl runs/a.mcap --log runs/b.mcap
  flotilla run config/missions/tank_experiment.yaml --key fleet.key --processes
  flotilla run config/missions/tank_experiment.yaml --key fleet.key --resume runs/killed.mcap
      (the daemon was killed mid-mission: the boats hold on their own meanwhile)
  flotilla run config/missions/example1_30_two_radios.yaml --sim --duration 20
  flotilla run config/missions/tank_experiment.yaml --sim --dashboard
  flotilla run config/missions/hil_fleet50.yaml --sim --dashboard --dashboard-port 0 --foxglove
"""

MAX_DURATION_S = 24 * 3600.0
MAX_REALTIME = 1000.0
SETTLE_S = 10.0           # after duration_s: time for the final holds to be acknowledged
CATCH_UP_S = 0.1          # --realtime: a run further behind the wall clock than this drops the lag


def add_arguments(parser):
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--sim", action="store_true",
                        help="run in the lockstep HIL harness instead of on the hardware")
    parser.add_argument("--agents", choices=AGENT_KINDS, default=None,
                        help="boat code in the HIL for every boat (default: the mission's "
                             "simulation.agents, else host)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the switching and the simulation (0)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of allocation (default: the mission's duration_s)")
    parser.add_argument("--policy", choices=("commanded", "arrivals"), default=None,
                        help="what X counts: the commanded task (the paper's) or arrivals only "
                             "(default: the mission's daemon.policy, else commanded)")
    parser.add_argument("--transit-aware", action=argparse.BooleanOptionalAction, default=None,
                        help="a boat in transit is not eligible to switch until it arrives "
                             "(default: the mission's daemon.transit_aware, else off)")
    parser.add_argument("--log", metavar="PATH", default=None,
                        help="MCAP recording of the run (default runs/MISSION-UTCTIME.mcap)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="the fleet's 32-byte signing key (hardware runs with radio.signing; mode 600)")
    parser.add_argument("--ctl", action="store_true",
                        help="--sim: serve `flotilla ctl` on the mission's bus section while it runs "
                             "(a hardware run always does)")
    parser.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None, metavar="X",
                        help="--sim: pace the simulated clock to X times the wall clock (1 when "
                             "given alone; default: as fast as it goes)")
    parser.add_argument("--replay-ctl", metavar="LOG", default=None,
                        help="--sim: apply the operator requests recorded in LOG (an earlier run's "
                             "MCAP, same --seed) at the simulated times they were applied there")
    parser.add_argument("--faults", metavar="FILE", default=None,
                        help="--sim: a HIL fault script (YAML: mocap dropouts, radio loss, link "
                             "down, boats off ...; docs/hil.md) carried out at its simulated times")
    parser.add_argument("--resume", metavar="RUN.mcap", default=None,
                        help="hardware runs: go on from the record of a run that was killed "
                             "(SIGKILL, a crash, a power cut): the boats are sent to the tasks "
                             "it had commanded, command ids and signing timestamps continue "
                             "above its own, and the mission runs what was left of its "
                             "duration; the record goes to a new --log")
    parser.add_argument("--processes", action="store_true",
                        help="hardware runs: each component in its own process on the Zenoh bus")
    parser.add_argument("--dashboard", action="store_true",
                        help="serve the live dashboard on 127.0.0.1 (the address and the token "
                             "for commands are printed at start; docs/dashboard.md); a --sim run "
                             "is then paced at the wall clock")
    parser.add_argument("--dashboard-port", type=int, default=None, metavar="P",
                        help="the dashboard's TCP port on 127.0.0.1 (default 8750; 0: a free one)")
    parser.add_argument("--foxglove", action="store_true",
                        help="serve the run live to Foxglove (foxglove-sdk WebSocket server on "
                             "127.0.0.1); a --sim run is then paced at the wall clock")
    parser.add_argument("--foxglove-port", type=int, default=None, metavar="P",
                        help="the Foxglove WebSocket port (default 8765; 0: a free one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument("--quiet", action="store_true",
                        help="no status while it runs (default: a live table on a terminal, "
                             "else a plain line every 10 s of wall time on stderr)")


def _log_path(args, mission):
    if args.log:
        path = Path(args.log)
    else:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        path = Path("runs") / f"{mission.name}-{stamp}.mcap"
    if path.exists() and path.is_dir():
        raise UsageError(f"--log {path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        existed = path.exists()
        with open(path, "ab"):            # writable? (the recorder opens it once the run starts)
            pass
        if not existed:
            path.unlink()                 # a start refused later leaves no empty file behind
    except OSError as err:
        raise UsageError(f"--log {path}: cannot write ({err.strerror})") from None
    return path


def run_sim(mission, seed=0, agents=None, duration_s=None, policy=None, transit_aware=None,
            progress=None, record=None, tlog=None, serve_ctl=False, realtime=None, replay=(),
            say=None, stop=None, faults=(), on_world=None):
    """The daemon on the lockstep HIL; returns (world, daemon). ``progress(t_s, daemon)``
    is called after every step (it decides itself how often to show anything).
    ``record``: the record to fill (a :class:`~ground_station.recorder.StreamingRecord`
    streams it to disk); ``tlog``: a path for the radio's .tlog, or a list (one per radio).

    ``serve_ctl``: answer ``flotilla ctl`` on the mission's bus section while it runs
    (the desk applies each request at the end of the allocation's next lockstep step).
    ``realtime``: pace the steps to ``realtime`` times the wall clock (None: as fast
    as it goes); a run more than ``CATCH_UP_S`` behind (a loaded machine) goes on from
    there rather than catching up at full speed. ``stop()``: True ends the mission early
    (every boat held, as a signal does on hardware). ``replay``: ``[(t_us, CtlRequest or str)]`` submitted to the desk so that
    each is applied at the step of simulated time ``t_us``
    (:func:`~ground_station.daemon.operator.recorded_requests` of an earlier run).
    ``say(line)``: where the operator-control line goes. ``faults``: parsed HIL faults
    (:func:`hil_tests.run.load_script`: mocap dropouts, radio loss, link down, boats
    switched off ...) the world carries out at their simulated times. ``on_world(world)``:
    called once the world is built, before its first step (a test's watcher)."""
    from hil_tests.world import LockstepWorld

    from ..daemon.station import DaemonStation

    seq = np.random.SeedSequence([int(seed), 0x0D4E])     # the daemon's own stream

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=duration_s, policy=policy,
                             transit_aware=transit_aware, module=mission.radio["module"], tlog=tlog,
                             seed=seed)

    world = LockstepWorld(mission, seed=seed, agents=agents, station=station, record=record,
                          faults=faults)
    daemon = world.station
    limit_s = daemon.ready_timeout_s + daemon.duration_s + SETTLE_S
    bus = server = pacer = None
    replay = sorted(replay, key=lambda r: r[0])        # stable: a step's requests in record order
    k = steps = 0
    try:
        if on_world is not None:
            on_world(world)
        if serve_ctl:
            from drivers.bus import Bus, keys

            from ..daemon.operator import OperatorServer

            bus = Bus.for_mission(mission).open()        # a busy port: one line
            server = OperatorServer(bus, daemon.operator)
            bus.announce("daemon")
            if say is not None:
                say(f"operator control on {keys.ctl(bus.site)} at {', '.join(bus.config.listen)}")
        if realtime:
            from hil_tests.wallclock import Pacer

            pacer = Pacer(world.step_us / 1e6 / realtime, time.monotonic())
        while not daemon.done and world.time() < limit_s:
            end_us = world.clock.now_us + world.step_us   # the time of the step about to run
            while k < len(replay) and replay[k][0] <= end_us:
                daemon.operator.submit(replay[k][1])
                k += 1
            if stop is not None and stop():
                if daemon.started_s is None:
                    break                           # nothing sent to move a boat yet
                if daemon.finished_s is None:       # the station's own end: holds, phase
                    daemon.duration_s = max(0.0, world.time() - daemon.started_s)
                    limit_s = min(limit_s, world.time() + SETTLE_S)
            if pacer is not None:
                lag_s = pacer.wait(steps)
                if lag_s > CATCH_UP_S:
                    pacer.origin_s += lag_s         # behind: go on from now, no fast-forward burst
            world.step()
            steps += 1
            if progress is not None:
                progress(world.time(), daemon)
    finally:
        if server is not None:
            server.close()                               # no new requests, then
        daemon.operator.close()                          # answer what is still open
        if bus is not None:
            bus.close()
        world.shutdown()
        daemon.recording.close()
    world.pacer = pacer
    return world, daemon


def _replay_requests(path, seed):
    """The operator requests recorded in the MCAP at ``path`` (made with seed ``seed``)."""
    from ..daemon.operator import recorded_requests
    from ..recorder import read_mcap, read_metadata

    try:
        meta = read_metadata(path).get("flotilla", {})
        entries = read_mcap(path)
    except OSError as err:
        raise UsageError(f"--replay-ctl {path}: cannot read ({err.strerror})") from None
    except Exception as err:  # noqa: BLE001 - not an MCAP file: one line
        raise UsageError(f"--replay-ctl {path}: not a flotilla run's MCAP ({err})") from None
    if "seed" in meta and str(meta["seed"]) != str(seed):
        raise UsageError(f"--replay-ctl {path}: recorded with --seed {meta['seed']}, this run has "
                         f"--seed {seed}: a replay needs the same seed")
    try:
        return recorded_requests(entries)
    except (KeyError, ValueError) as err:
        raise UsageError(f"--replay-ctl {path}: a /daemon/operator entry without {err} "
                         "(recorded before replays were possible)") from None


def _resume_point(args, mission):
    """``--resume RUN.mcap``: the killed run's :class:`~ground_station.daemon.resume.ResumePoint`
    (one line and exit 2 when it cannot be resumed, or with flags it decides itself)."""
    if args.resume is None:
        return None
    if args.sim or args.processes:
        raise UsageError("--resume is for a hardware run in one process (not with --sim or "
                         "--processes)")
    for flag, value in (("--duration", args.duration), ("--policy", args.policy),
                        ("--transit-aware", args.transit_aware)):
        if value is not None:
            raise UsageError(f"--resume takes {flag} from the run it resumes: leave {flag} out")
    if args.log and Path(args.log).resolve() == Path(args.resume).resolve():
        raise UsageError(f"--log {args.log}: is the record being resumed: give the new run "
                         "another --log")
    from ..daemon.resume import read_resume_point

    return read_resume_point(args.resume, mission)


def _processes(args, mission, log):
    """Every component a child process (ground_station.daemon.components.supervise);
    the allocation's summary at the end (no live status: the station is in the children)."""
    from drivers.bus import bus_config_from_mission

    from ..daemon.components.supervise import Supervisor

    if args.sim:
        raise UsageError("--processes is for hardware runs (wall clock); --sim runs every "
                         "component in this process, in lockstep")
    if args.agents:
        raise UsageError("--agents picks the boat code of the HIL: it goes with --sim")
    if args.key:
        from ..daemon.hardware import read_key

        read_key(args.key)                     # refused here, not in a child
    sup = Supervisor(args.mission, mission, bus_config_from_mission(mission), log, key=args.key,
                     seed=args.seed, duration_s=args.duration, policy=args.policy,
                     transit_aware=args.transit_aware)
    t0 = time.perf_counter()
    with sup:
        summary = sup.wait()
    for k in ("component", "log", "stopped_by", "done"):
        summary.pop(k, None)
    summary.update({"wall_s": round(time.perf_counter() - t0, 3), "log": str(log),
                    "seed": args.seed, "agents": ["hardware"], "commands": sup.command_stats()})
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{mission.name}: {summary['duration_s']:.1f} s of allocation in {summary['wall_s']:.1f} s "
          f"wall (components as processes, seed {args.seed})")
    print(f"  switches {summary['switches']}; final counts "
          + ", ".join(f"{k} {v}" for k, v in summary["final_counts"].items()))
    c = summary["commands"]
    print(f"  commands: {c['sent']} sent, {c['retries']} retries, {c['acked']} acknowledged, "
          f"{c['failed']} failed")
    print(f"  log {log} (and {log.with_suffix('')}.NAME.mcap per component)")
    return 0


def run(args):
    mission = load_mission(args.mission)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.duration is not None and not 0 < args.duration <= MAX_DURATION_S:
        raise UsageError(f"--duration must be in (0, {MAX_DURATION_S:g}] s, got {args.duration:g}")
    _check_live_flags(args)
    args.resume_point = _resume_point(args, mission)
    log = _log_path(args, mission)
    if args.processes:
        if args.dashboard or args.foxglove:
            raise UsageError("--dashboard and --foxglove need the station in this process: "
                             "not with --processes")
        return _processes(args, mission, log)
    if args.sim and args.realtime is None and (args.dashboard or args.foxglove):
        args.realtime = 1.0               # something to watch goes at the wall clock
    display, reporter = _status_display(args)
    live = _live_views(args)              # bound and listening before the run: a busy port is one line
    try:
        progress = _chain(reporter, *live)
        with display:
            daemon, record, agents, world, wall, stopped_by = _run(args, mission, log, progress)
            if reporter is not None:
                reporter.final(daemon)
            for view in live:
                view.final(daemon)
    finally:
        for view in live:
            view.close()
    extra = {}
    for view in live:
        extra.update(view.stats())
    return _report(args, mission, log, daemon, record, agents, world, wall, stopped_by, extra)


def _check_live_flags(args):
    for flag, port in (("--dashboard-port", args.dashboard_port), ("--foxglove-port", args.foxglove_port)):
        if port is not None and not 0 <= port <= 65535:
            raise UsageError(f"{flag} must be a TCP port 0..65535 (0: a free one), got {port}")
    if args.dashboard_port is not None and not args.dashboard:
        raise UsageError("--dashboard-port goes with --dashboard")
    if args.foxglove_port is not None and not args.foxglove:
        raise UsageError("--foxglove-port goes with --foxglove")


def _live_views(args):
    """The dashboard and the Foxglove server the flags ask for, started; each a progress
    callback with final(), stats() and close(). Their addresses go to stderr."""
    views = []
    try:
        if args.dashboard:
            from ..dashboard.server import DEFAULT_PORT, Dashboard

            port = DEFAULT_PORT if args.dashboard_port is None else args.dashboard_port
            dash = Dashboard(port=port).start()
            views.append(dash)
            print(f"flotilla run: dashboard {dash.url}#token={dash.token}\n"
                  f"flotilla run: commands from the dashboard need the token {dash.token}",
                  file=sys.stderr, flush=True)
        if args.foxglove:
            from ..dashboard.foxglove_live import DEFAULT_PORT, FoxgloveLive

            port = DEFAULT_PORT if args.foxglove_port is None else args.foxglove_port
            fox = FoxgloveLive(port=port).start()
            views.append(fox)
            print(f"flotilla run: foxglove ws://127.0.0.1:{fox.port} (layout "
                  f"config/foxglove_layout.json)", file=sys.stderr, flush=True)
    except BaseException:
        for view in views:
            view.close()
        raise
    return views


def _chain(*callbacks):
    """One progress callback calling each of ``callbacks`` (None ones left out)."""
    cbs = [c for c in callbacks if c is not None]
    if not cbs:
        return None
    if len(cbs) == 1:
        return cbs[0]

    def progress(t_s, station):
        for cb in cbs:
            cb(t_s, station)
    return progress


class _SimSignals:
    """A paced --sim run: the first SIGINT or SIGTERM ends the mission early (``stop()``
    turns True, the station holds every boat), a second one stops at once."""

    def __init__(self):
        import signal

        self.stopped_by = None
        self._saved = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._saved.append((sig, signal.signal(sig, self._on)))

    def _on(self, sig, frame):
        import signal

        if self.stopped_by is not None:
            raise KeyboardInterrupt
        self.stopped_by = signal.Signals(sig).name
        print(f"flotilla run: {self.stopped_by}: ending the mission, holding every boat",
              file=sys.stderr, flush=True)

    def __call__(self):
        return self.stopped_by is not None

    def restore(self):
        import signal

        for sig, old in self._saved:
            signal.signal(sig, old)


def _status_display(args):
    """(context manager, progress callback or None): the live rich status on a terminal
    (not with --json); else plain lines on stderr, no escape codes: when the mission
    starts and ends, every PLAIN_PERIOD_S of wall time between, and one at the end
    (a fleet that never gets ready gives only its error line); nothing with --quiet."""
    from contextlib import nullcontext

    from ..daemon import status as S

    if args.quiet:
        return nullcontext(), None
    if sys.stderr.isatty() and not args.json:
        from rich.console import Console

        live = S.LiveStatus(Console(file=sys.stderr))
        return live, S.StatusReporter(live.show, S.LIVE_PERIOD_S)
    plain = S.PlainStatus(sys.stderr)
    return plain, S.StatusReporter(plain.show, S.PLAIN_PERIOD_S, at_first_call=False)


def _run(args, mission, log, progress):
    world = stopped_by = None
    t0 = time.perf_counter()
    if args.sim and args.key:
        raise UsageError("--key is for hardware runs: the HIL draws the fleet key from --seed")
    if not args.sim and args.agents:
        raise UsageError("--agents picks the boat code of the HIL: it goes with --sim")
    for flag, value in (("--ctl", args.ctl), ("--realtime", args.realtime),
                        ("--replay-ctl", args.replay_ctl)):
        if value and not args.sim:
            raise UsageError(f"{flag} goes with --sim (a hardware run serves flotilla ctl and runs "
                             "on the wall clock anyway)")
    if args.realtime is not None and not 0 < args.realtime <= MAX_REALTIME:
        raise UsageError(f"--realtime must be in (0, {MAX_REALTIME:g}], got {args.realtime:g}")
    replay = _replay_requests(args.replay_ctl, args.seed) if args.replay_ctl else ()
    faults = ()
    if args.faults:
        if not args.sim:
            raise UsageError("--faults scripts the HIL's faults: it goes with --sim")
        from hil_tests.run import load_script

        faults, commands = load_script(mission, args.faults)
        if commands:
            raise UsageError(f"--faults {args.faults}: has commands; the daemon gives the commands "
                             "(the script's faults only)")
    key = None
    if not args.sim:          # before the log is opened: a start refused for its key leaves no file
        from ..daemon.hardware import read_key, require_key

        key = read_key(args.key) if args.key else None
        require_key(mission, key)
    # streamed as it is made (docs/daemon.md, "Recording"); a hardware run keeps nothing in memory
    record = StreamingRecord(str(log), metadata={"mission": mission.source, "seed": args.seed,
                                                 "clock": "simulated" if args.sim else "wall"},
                             names={b.system_id: b.name for b in mission.boats}, keep=args.sim,
                             flush_on_add=args.sim,     # hardware: at a pass's end, not inside it
                             flush_every_s=FLUSH_EVERY_S if args.sim else HARDWARE_FLUSH_EVERY_S)
    try:
        if args.sim:
            def say(line):
                if not args.quiet:
                    print(f"flotilla run: {line}", file=sys.stderr, flush=True)

            signals = _SimSignals() if args.realtime else None
            try:
                world, daemon = run_sim(mission, args.seed, args.agents, args.duration, args.policy,
                                        args.transit_aware, progress, record=record,
                                        tlog=tlog_paths(log, len(mission.radio_list)),
                                        serve_ctl=args.ctl,
                                        realtime=args.realtime, replay=replay, say=say, stop=signals,
                                        faults=faults)
            finally:
                if signals is not None:
                    signals.restore()
                    stopped_by = signals.stopped_by
            agents = sorted(set(world.kinds))
            record.close(metadata={"agents": ",".join(world.kinds)})
        else:
            from ..daemon.hardware import run_hardware

            agents = ["hardware"]

            def say(line):      # sys.stderr now: the live status redirects it above its table
                print(f"flotilla run: {line}", file=sys.stderr, flush=True)

            resume = getattr(args, "resume_point", None)
            if resume is not None:
                say(f"resuming {resume.path}: {resume.elapsed_s:.1f} s of the mission had run, "
                    f"{resume.remaining_s:.1f} s to go; command ids from "
                    + ", ".join(str(i) for i in resume.first_ids))
            sup = run_hardware(mission, record, key=key, seed=args.seed, duration_s=args.duration,
                               policy=args.policy, transit_aware=args.transit_aware,
                               progress=progress, say=say,
                               tlog=tlog_paths(log, len(mission.radio_list)), resume=resume)
            daemon, stopped_by = sup.daemon, sup.stopped_by
    finally:
        record.close()
    wall = time.perf_counter() - t0
    return daemon, record, agents, world, wall, stopped_by


def _report(args, mission, log, daemon, record, agents, world, wall, stopped_by=None, extra=None):
    """Print the summary (``extra``: more keys for --json); the exit status: 130 after
    Ctrl-C (SIGINT), else 0."""
    from ..daemon.status import BAND_SIGMAS, link_summary, station_prediction

    summary = daemon.summary()
    pred = station_prediction(daemon)
    summary.update({"wall_s": round(wall, 3), "log": str(log), "seed": args.seed,
                    "agents": agents, "link": link_summary(daemon),
                    "predicted": None if pred is None else {
                        "method": pred.method, "band": f"mean +-{BAND_SIGMAS:g} sd, clipped to [0, N]",
                        "tasks": {n: {"mean": pred.mean[i], "variance": pred.variance[i],
                                      "band": list(pred.band(i))}
                                  for i, n in enumerate(mission.task_names)}}})
    summary.update(extra or {})
    if not args.sim or stopped_by is not None:
        summary["stopped_by"] = stopped_by
    if args.sim:
        summary["operator"] = {"served": bool(args.ctl), "replayed_from": args.replay_ctl,
                               "requests": len({m["request_id"] for _, m in record.topic("/daemon/operator")
                                                if "request_id" in m})}
        pacer = getattr(world, "pacer", None)
        if pacer is not None:
            summary["realtime"] = {"factor": args.realtime, "overruns": pacer.overruns,
                                   "max_lag_s": round(pacer.max_lag_s, 6)}
    status = 130 if stopped_by == "SIGINT" else 0
    if args.json:
        print(json.dumps(summary, indent=2))
        return status
    print(f"{mission.name}: {summary['duration_s']:.1f} s of allocation in {wall:.1f} s wall "
          f"({', '.join(summary['agents'])} agents, seed {args.seed})")
    print(f"  switches {summary['switches']} (per boat: "
          + ", ".join(f"{k} {v}" for k, v in summary["switches_per_boat"].items()) + ")")
    target = dict(zip(mission.task_names, (int(v) for v in mission.target)))
    p = summary["predicted"]
    print("  task   final  target  time-average mean  variance  predicted mean  variance"
          + (f" ({p['method']})" if p else ""))
    for name in mission.task_names:
        ta = summary["time_average"][name]
        pt = f"{p['tasks'][name]['mean']:14.2f}  {p['tasks'][name]['variance']:8.2f}" if p else "    -"
        print(f"  {name:<6} {summary['final_counts'][name]:5d}  {target[name]:6d}  "
              f"{ta['mean']:17.2f}  {ta['variance']:8.2f}  {pt}")
    c = summary["commands"]
    print(f"  commands: {c['sent']} sent, {c['retries']} retries, {c['acked']} acknowledged, "
          f"{c['failed']} failed")
    lk = summary["link"]
    ack = lk["ack_latency_s"]
    rate = "-" if lk["mocap_rate_hz"] is None else f"{lk['mocap_rate_hz']:.1f}"
    load = "-" if lk["load_out"] is None else f"{100 * lk['load_out']:.0f}% out, {100 * lk['load_in']:.0f}% in"
    print(f"  link: mocap {rate} of {lk['mocap_nominal_hz']:g} Hz, {lk['mocap_frames_lost']} frames lost; "
          f"radio {load}; {lk['tx_status_failed']} TX status failures; ACK latency "
          + ("-" if not ack["n"] else f"mean {1e3 * ack['mean']:.0f} ms, max {1e3 * ack['max']:.0f} ms"))
    if len(lk["radios"]) > 1:
        for r in lk["radios"]:
            rl = "-" if r["load_out"] is None else \
                f"{100 * r['load_out']:.0f}% out, {100 * r['load_in']:.0f}% in"
            print(f"  radio {r['radio']} ({r['port']}, channel {r['channel']}, {len(r['boats'])} boats): "
                  f"{rl} of {r['capacity_bytes_per_s']:.0f} B/s; {r['relays_sent']} pose relays; "
                  f"{r['commands']['acked']} ACKs; {r['tx_status_failed']} TX status failures")
    for w in lk["warnings"]:
        print(f"  warning: {w}")
    if summary.get("stopped_by"):
        print(f"  stopped early by {summary['stopped_by']}")
    print(f"  log {log} (and {', '.join(p.name for p in tlog_paths(log, len(mission.radio_list)))})")
    return status
