"""Operator control of `flotilla run --sim` over the bus, and its replay.

A real `flotilla run MISSION --sim --ctl --realtime 2` subprocess (the lockstep HIL paced to
twice the wall clock, the operator desk served on the mission's bus) and real `flotilla ctl`
subprocesses against it: pause stops the switching, e-stop all stops every boat (the HIL's
truth: each boat's state machine in ESTOP, its thrusters off; the daemon's confirmations
from telemetry), and a second run with --replay-ctl applies the recorded requests at the same
simulated steps and gives the same record, entry for entry.

The mission is the tank experiment with gains of 1/s (about 8 switches a second while
every boat is eligible), so a pause of a few simulated seconds without a switch says
something (e^-16 by chance).
"""

import json
import subprocess
import sys
import time

import pytest

from drivers.bus import free_loopback_endpoint
from ground_station.recorder import read_mcap

TANK = "config/missions/tank_experiment.yaml"
SITE = "mcoste_tank"
ESTOP = 4                                   # FLOTILLA_BOAT_STATE
CLI = [sys.executable, "-m", "ground_station.cli"]


@pytest.fixture
def fast_mission(tmp_path):
    text = open(TANK).read().replace('": 0.01\n', '": 1.0\n')
    assert text.count('": 1.0\n') == 8
    endpoint = free_loopback_endpoint()
    path = tmp_path / "fast.yaml"
    path.write_text(text + f"\nbus:\n  listen: [\"{endpoint}\"]\n")
    return path, endpoint


def ctl(*argv):
    p = subprocess.run([*CLI, "ctl", *map(str, argv), "--json"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def wait_for_line(proc, words, limit_s=60.0):
    """Read the run's stderr until a line holds ``words``; returns the lines read."""
    lines, t0 = [], time.monotonic()
    while time.monotonic() - t0 < limit_s:
        line = proc.stderr.readline()
        if not line:
            raise AssertionError(f"the run ended before {words!r}: {''.join(lines)[-500:]}")
        lines.append(line)
        if words in line:
            return lines
    raise AssertionError(f"no {words!r} in {limit_s:g} s")


def applied(entries, action):
    """Simulated seconds the action was applied at (its first /daemon/operator entry)."""
    return next(t / 1e6 for tp, t, m in entries if tp == "/daemon/operator" and m["action"] == action)


def test_ctl_pauses_and_estops_a_running_sim_and_the_run_replays(fast_mission, tmp_path):
    mission, endpoint = fast_mission
    where = ["--site", SITE, "--connect", endpoint]
    log = tmp_path / "steered.mcap"
    run = subprocess.Popen([*CLI, "run", mission, "--sim", "--ctl", "--realtime", "2", "--seed", "5",
                            "--duration", "24", "--json", "--log", log],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = wait_for_line(run, "running")           # the mission started (the plain status)
        assert any(f"operator control on flotilla/{SITE}/ctl at {endpoint}" in x for x in lines)
        time.sleep(0.5)                                  # about 1 s simulated of switching
        s = ctl("pause", "--mission", mission)           # the site and endpoint from the mission
        assert s["status"] == "done" and "paused" in s["detail"]
        time.sleep(1.5)                                  # about 3 s simulated
        assert ctl("resume", "all", *where)["status"] == "done"
        time.sleep(0.5)
        s = ctl("estop", "all", *where)                  # quick: no mission to load
        assert s["status"] == "done", s
        assert {b: v["outcome"] for b, v in s["boats"].items()} == \
            {f"boat{i}": "confirmed" for i in range(1, 5)}
        out, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, err
    summary = json.loads(out)
    entries = read_mcap(log)

    # pause: no switch from its step to the resume's, switches before and after
    tp, tr, te = applied(entries, "pause"), applied(entries, "resume"), applied(entries, "estop")
    switches = [t / 1e6 for tp_, t, _ in entries if tp_ == "/daemon/switch"]
    print(f"\napplied at simulated s: pause {tp:.2f}, resume {tr:.2f}, estop {te:.2f}; "
          f"confirmed after {max(v['after_s'] for v in s['boats'].values()):.3f} s")
    assert tr - tp > 1.5, (tp, tr)
    assert not [t for t in switches if tp <= t <= tr], "a switch while paused"
    assert any(t < tp for t in switches) and any(tr < t < te for t in switches), (switches, tp, tr, te)
    assert summary["paused_s"] == pytest.approx(tr - tp, abs=1e-6)

    # e-stop all: every boat's state machine in ESTOP and its thrusters off within 0.5 s, and
    # so until the end (the HIL records changes); no switch after it (X is empty)
    for sysid in range(1, 5):
        states = [(t / 1e6, m["state"]) for tp_, t, m in entries
                  if tp_ == "/boat/state" and m["boat"] == sysid and t / 1e6 > te]
        # a go already on the air when the e-stop was applied may land first (the boat then
        # goes GO for a few ms): ESTOP within 0.5 s, and nothing else from then on
        first = next((k for k, (_, st_) in enumerate(states) if st_ == ESTOP), None)
        assert first is not None and states[first][0] < te + 0.5, (sysid, states)
        assert {st_ for _, st_ in states[first:]} == {ESTOP}, (sysid, states)
        motors = [(t / 1e6, m["left_permille"], m["right_permille"]) for tp_, t, m in entries
                  if tp_ == "/boat/motors" and m["boat"] == sysid and t / 1e6 > te]
        off = [k for k, (t_, left, right) in enumerate(motors)
               if left == 0 and right == 0 and t_ >= states[first][0] - 0.05]
        assert off and motors[off[0]][0] < te + 0.5, (sysid, motors[:5])
        assert all(left == 0 and right == 0 for _, left, right in motors[off[0]:]), (sysid, motors)
    assert not [t for t in switches if t > te]
    ops = [m for tp_, _, m in entries if tp_ == "/daemon/operator"]
    assert [m["action"] for m in ops] == ["pause", "resume", "estop", "estop"]
    assert all("@" in m["sender"] and " pid " in m["sender"] for m in ops)
    assert summary["operator"] == {"served": True, "replayed_from": None, "requests": 3}
    # paced: about 26 s simulated at twice the wall clock
    assert summary["realtime"]["factor"] == 2.0 and summary["wall_s"] > 12.0, summary["wall_s"]

    # the replay: the same requests at the same steps, the same record (no bus, no pacing)
    again = tmp_path / "replayed.mcap"
    p = subprocess.run([*CLI, "run", mission, "--sim", "--seed", "5", "--duration", "24", "--json",
                        "--replay-ctl", log, "--log", again], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["operator"] == {"served": False, "replayed_from": str(log),
                                                "requests": 3}
    replayed = read_mcap(again)
    assert len(replayed) == len(entries) and replayed == entries


def test_sim_operator_flags_are_checked_in_one_line(fast_mission, tmp_path, capsys):
    from ground_station.cli import main

    mission, _ = fast_mission
    for argv, words in [(["--ctl"], "--ctl goes with --sim"),
                        (["--realtime"], "--realtime goes with --sim"),
                        (["--sim", "--realtime", "0"], "--realtime must be in (0, 1000]"),
                        (["--sim", "--replay-ctl", str(tmp_path / "none.mcap")], "cannot read")]:
        assert main(["run", str(mission), "--quiet", "--log", str(tmp_path / "x.mcap"), *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)
    # a replay needs the run's own seed
    first = tmp_path / "first.mcap"
    assert main(["run", str(mission), "--sim", "--quiet", "--duration", "1", "--seed", "3", "--json",
                 "--log", str(first)]) == 0
    capsys.readouterr()
    assert main(["run", str(mission), "--sim", "--quiet", "--seed", "4", "--replay-ctl", str(first),
                 "--log", str(tmp_path / "y.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "recorded with --seed 3, this run has --seed 4" in err[0], err


def test_pacing_changes_nothing_in_the_run(fast_mission):
    """--realtime only waits between steps: the same seed gives the same record, and the
    paced run takes at least its simulated time over the factor."""
    import time as _time

    from ground_station.commands.run import run_sim
    from ground_station.mission.loader import load_mission

    mission = load_mission(fast_mission[0])
    fast, _ = run_sim(mission, seed=6, duration_s=1.0)
    seen = []
    paced, _ = run_sim(mission, seed=6, duration_s=1.0, realtime=2.0,
                       progress=lambda t, d: seen.append((_time.perf_counter(), t)))
    assert paced.record.digest() == fast.record.digest()
    assert paced.pacer is not None and fast.pacer is None
    (w0, t0), (w1, t1) = seen[0], seen[-1]
    assert w1 - w0 >= (t1 - t0) / 2.0 - 0.02, (w1 - w0, t1 - t0)      # half the simulated time
