"""`flotilla replay RUN.mcap --dashboard`: a recorded run on the live dashboard's page.

The view (ground_station/dashboard/replay_view.py) against the record it plays:
at the end the page's switches, switch log, counts and time averages are the
run's own (its --json summary); each decision shows from its own instant,
never before; the poses are the last recorded frame's; a boat sent away is in
transit. An altered recording shows the difference from the instant of the
decision that differs, and the command exits 1. End to end in Debian's
headless Chromium: the page loads as a replay (no e-stop, no controls), the
boats move, the counts and the switch log fill up to the run's, a command is
refused (409) and the command exits 0 with the replay's line.
"""

import json
import signal
import subprocess
import sys
import urllib.error
import urllib.request

import pytest

from ground_station.dashboard.replay_view import ReplayView
from ground_station.report.run import load_run
from report_runs import fast_run, rewrite
from tests.browser import ROOT, chromium_page, wait_until


@pytest.fixture(scope="module")
def recorded():
    log, summary = fast_run("beta")
    return log, summary, load_run(log)


def test_at_the_end_the_page_shows_the_runs_own_figures(recorded):
    _log, summary, run = recorded
    view = ReplayView(run)
    assert view.advance_to(10 ** 12)
    snap = view.snapshot()
    names = run.mission().task_names
    assert snap["switches"] == summary["switches"] == len(run.topic("/daemon/switch")) > 3
    assert snap["counts"] == [summary["final_counts"][n] for n in names]
    for i, n in enumerate(names):
        assert snap["time_mean"][i] == pytest.approx(summary["time_average"][n]["mean"], abs=2e-3)
    per_boat = dict(zip(view.boats, snap["boats"]["switches"]))
    assert per_boat == summary["switches_per_boat"]
    log = [(round(t / 1e6, 3), m["boat"], m["src"], m["dst"]) for t, m in run.topic("/daemon/switch")]
    assert [tuple(e) for e in snap["switch_log"]] == log[-len(snap["switch_log"]):]
    assert snap["phase"] == "done" and snap["replay"]["mismatch"] is None
    assert view.verdict() == f"{summary['switches']} decision(s) replayed, all the same"


def test_each_decision_shows_from_its_instant_and_the_poses_are_the_records(recorded):
    _log, _summary, run = recorded
    view = ReplayView(run)
    switches = run.topic("/daemon/switch")
    t1, first = switches[0]
    view.advance_to(t1 - 1)
    before = view.snapshot()
    assert before["switches"] == 0 and before["switch_log"] == []
    view.advance_to(t1)
    after = view.snapshot()
    assert after["switches"] == 1 and after["switch_log"][0][1] == first["boat"]
    i = view.boats.index(first["boat"])
    assert after["boats"]["commanded"][i] == first["dst"]
    # the boat sent away is in transit until it arrives
    view.advance_to(t1 + 200_000)
    assert view.snapshot()["boats"]["state"][i] == "transit"
    # the poses: the last /mocap/frame at or before the page's time
    frames = run.topic("/mocap/frame")
    t_f, frame = max(((t, m) for t, m in frames if t <= t1 + 200_000), key=lambda e: e[0])
    snap = view.snapshot()
    sid = {b.name: b.system_id for b in run.mission().boats}
    for k, name in enumerate(view.boats):
        j = frame["boat"].index(sid[name])
        assert snap["boats"]["x_m"][k] == round(frame["x_m"][j], 3)
        assert snap["boats"]["yaw_rad"][k] == round(frame["yaw_rad"][j], 3)


def test_an_altered_recording_shows_its_difference_from_that_decision(recorded, tmp_path):
    log, _summary, run = recorded
    boats = run.config["boats"]

    def other_boat(es):        # the run's 3rd decision said to have gone to another boat
        i = [k for k, e in enumerate(es) if e[0] == "/daemon/switch"][2]
        es[i][2]["boat"] = boats[(boats.index(es[i][2]["boat"]) + 1) % len(boats)]
        return es

    bad = rewrite(log, tmp_path / "other.mcap", other_boat)
    view = ReplayView(load_run(bad))
    t3 = run.topic("/daemon/switch")[2][0]
    view.advance_to(t3 - 1)
    snap = view.snapshot()
    assert snap["switches"] == 2 and not snap["phase"].startswith("replay differs")
    view.advance_to(t3)
    snap = view.snapshot()
    assert snap["phase"].startswith("replay differs: switch 3: expected"), snap["phase"]
    assert snap["replay"]["mismatch"] and snap["switches"] == 2
    proc = subprocess.run([sys.executable, "-m", "ground_station.cli", "replay", str(bad),
                           "--dashboard", "--dashboard-port", "0", "--no-wait", "--exit",
                           "--speed", "1000"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "first difference after 2 matching decision(s): switch 3:" in proc.stderr


def test_the_options_go_with_dashboard_and_speed_is_checked(recorded):
    log = str(recorded[0])
    for args, why in ((["--speed", "2"], "go with --dashboard"),
                      (["--dashboard", "--speed", "0"], "above 0"),
                      (["--dashboard", "--speed", "nan"], "above 0")):
        proc = subprocess.run([sys.executable, "-m", "ground_station.cli", "replay", log, *args],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
        last = proc.stderr.strip().splitlines()[-1]            # after argparse's usage, if any
        assert proc.returncode == 2 and why in last and last.startswith("flotilla replay"), proc.stderr


def test_a_recorded_run_plays_in_a_headless_browser(recorded, tmp_path):
    log, summary, run = recorded
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "replay", str(log),
                             "--dashboard", "--dashboard-port", "0", "--speed", "4"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        for line in proc.stderr:
            if " on http://127.0.0.1:" in line:
                url = line.split(" on ", 1)[1].split(" ", 1)[0]
                break
        assert url, "no page line"
        with chromium_page(tmp_path / "chromium-profile", viewport=(1400, 800)) as page:
            page.goto(url)
            page.wait_for_function("window.flotilla.state !== null", timeout=20_000)
            assert page.title() == "Flotilla: tank_experiment (replay)"
            assert page.is_hidden("#estop") and page.is_hidden(".controls") and page.is_visible("#replay")
            assert "REPLAY of" in page.text_content("#replay")
            first = page.evaluate("window.flotilla.drawnBoats")
            wait_until(lambda: page.evaluate("window.flotilla.drawnBoats") != first, 10, "boats move")
            wait_until(lambda: page.evaluate("window.flotilla.state.switches") >= 1, 30, "a switch")
            wait_until(lambda: page.evaluate("window.flotilla.state.replay.finished"), 60,
                       "the run played to its end")
            st = page.evaluate("window.flotilla.state")
            assert st["switches"] == summary["switches"]
            names = run.mission().task_names
            assert st["counts"] == [summary["final_counts"][n] for n in names]
            page.wait_for_timeout(400)                  # the tables redraw at 5 a second
            assert page.locator("#switch-log div").count() == min(summary["switches"], 40)
            page.screenshot(path=str(tmp_path / "replay.png"), full_page=True)
            print("screenshot:", tmp_path / "replay.png")
        req = urllib.request.Request(url + "api/ctl", method="POST",
                                     data=json.dumps({"action": "estop"}).encode(),
                                     headers={"Content-Type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=10)
        assert err.value.code == 409 and "recorded run" in err.value.read().decode()
        proc.send_signal(signal.SIGINT)
        out, rest = proc.communicate(timeout=30)
        assert proc.returncode == 0, rest
        assert f"{summary['switches']} decision(s) replayed, all the same" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
