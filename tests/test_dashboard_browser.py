"""The live dashboard end to end: `flotilla run --sim --dashboard` and Debian's headless Chromium.

One HIL run (the tank with gains 0.3/s, so X moves within a second or two,
paced at the wall clock) and one browser for the module, the tests in order:
the page loads, the boats move on it, the counts update, a command without
the run's token (or with a wrong one) is refused and changes nothing, and
the page's e-stop stops every boat in the HIL: the page shows every boat's
telemetry saying ESTOP, and after the run the recording shows every boat's
own state machine in ESTOP with its thrusters off and its FLOTILLA_BOAT_STATUS
saying so. A screenshot goes to the test's tmp_path (its path is printed).
"""

import time

import pytest

from ground_station.recorder import read_mcap
from tests.browser import RunChild, chromium_page, fast_tank, wait_until

ESTOP = 4                   # FLOTILLA_BOAT_STATE_ESTOP


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dashboard")
    mission = fast_tank(tmp / "tank_fast.yaml")
    log = tmp / "run.mcap"
    run = RunChild(mission, "--seed", "5", "--duration", "60", "--log", log, "--json")
    try:
        with chromium_page(tmp / "chromium-profile", viewport=(1400, 700)) as page:
            page.goto(run.url + "#token=" + run.token)
            yield {"run": run, "page": page, "tmp": tmp, "log": log}
    finally:
        run.kill()


def state(page):
    return page.evaluate("window.flotilla.state")


def test_the_page_loads(live):
    page, run = live["page"], live["run"]
    page.wait_for_function("window.flotilla.mission !== null && window.flotilla.updates > 3",
                           timeout=20_000)
    assert page.title() == "Flotilla: tank_experiment"
    assert page.text_content("#conn") == "live"
    assert page.evaluate("window.flotilla.mission.boats") == ["boat1", "boat2", "boat3", "boat4"]
    # the e-stop is on screen wherever the page is scrolled to (one click, at all times)
    for y in (0, 10_000):
        page.evaluate(f"window.scrollTo(0, {y})")
        box = page.locator("#estop").bounding_box()
        assert box and box["y"] >= 0 and box["y"] + box["height"] <= page.viewport_size["height"]
        assert page.evaluate("document.elementFromPoint(%f, %f).id" % (box["x"] + box["width"] / 2,
                                                                       box["y"] + box["height"] / 2)) == "estop"
    page.evaluate("window.scrollTo(0, 0)")
    # the token is not in the page's address any more, nor anywhere the server gives out
    assert run.token not in page.url and run.token not in page.content()


def test_boats_move(live):
    page = live["page"]
    page.wait_for_function("window.flotilla.drawnBoats.length === 4", timeout=20_000)
    # the mission started and every boat says it is under way (GO) or circling (CIRCLE)
    page.wait_for_function("window.flotilla.state.phase === 'running' && "
                           "window.flotilla.state.boats.telemetry.every(s => s === 1 || s === 2)",
                           timeout=20_000)
    t0, before = state(page)["t_s"], {n: (x, y) for n, x, y in page.evaluate("window.flotilla.drawnBoats")}
    time.sleep(1.5)
    t1, after = state(page)["t_s"], {n: (x, y) for n, x, y in page.evaluate("window.flotilla.drawnBoats")}
    assert 0.8 < t1 - t0 < 2.5                    # paced at the wall clock: about 1.5 s
    moved = {n: abs(after[n][0] - before[n][0]) + abs(after[n][1] - before[n][1]) for n in before}
    assert all(d >= 3 for d in moved.values()), moved      # pixels on the tank canvas


def test_counts_update(live):
    page = live["page"]
    cells = lambda: [int(c) for c in page.eval_on_selector_all("#counts td.x", "els => els.map(e => e.textContent)")]
    wait_until(lambda: len(cells()) == 4, 10, "the counts table")
    first = cells()
    assert sum(first) == 4
    changed = wait_until(lambda: cells() != first and cells(), 20, f"the counts to change from {first}")
    assert sum(changed) == 4
    # the table (redrawn 5 times a second) shows the counts of the newest snapshot
    wait_until(lambda: cells() == state(page)["counts"], 10, "the table to show the snapshot's X")
    assert page.text_content("#switch-log") != "no switch yet"


def test_a_command_without_the_token_is_refused(live):
    page = live["page"]
    assert state(page)["paused"] is False
    page.fill("#token", "")
    page.click("#pause")
    page.wait_for_function("window.flotilla.ctl.length >= 1", timeout=10_000)
    page.fill("#token", "not-" + live["run"].token)
    page.click("#pause")
    page.wait_for_function("window.flotilla.ctl.length >= 2", timeout=10_000)
    answers = page.evaluate("window.flotilla.ctl")
    assert [(a["status"], a["http"]) for a in answers] == [("refused", 401), ("refused", 401)]
    time.sleep(0.5)
    assert state(page)["paused"] is False          # nothing was done
    page.fill("#token", live["run"].token)


def test_estop_from_the_page_stops_every_boat(live):
    page, run, tmp = live["page"], live["run"], live["tmp"]
    n_before = len(page.evaluate("window.flotilla.ctl"))
    page.click("#estop")                           # one click, no confirmation
    page.wait_for_function(f"window.flotilla.ctl.length > {n_before}", timeout=10_000)
    answer = page.evaluate("window.flotilla.ctl")[-1]
    assert (answer["action"], answer["status"]) == ("estop", "done"), answer
    assert sorted(b[0] for b in answer["boats"]) == ["boat1", "boat2", "boat3", "boat4"]
    assert all(b[1] == "confirmed" for b in answer["boats"]), answer
    # every boat's own telemetry (its 1 Hz status) says ESTOP on the page
    page.wait_for_function(
        "[...document.querySelectorAll('#boats tr[data-boat]')].length === 4 && "
        "[...document.querySelectorAll('#boats tr[data-boat]')].every(r => r.dataset.telemetry === 'ESTOP')",
        timeout=10_000)
    st = state(page)
    assert st["boats"]["telemetry"] == [ESTOP] * 4
    assert st["boats"]["stopped"] == ["estop"] * 4
    shot = tmp / "dashboard.png"
    page.screenshot(path=str(shot), full_page=True)
    print(f"\ndashboard screenshot: {shot}")
    t_estop_us = int(st["t_s"] * 1e6)

    rc, _ = run.stop()
    assert rc == 0, "".join(run.lines)
    entries = read_mcap(str(live["log"]))
    ops = [m for topic, t, m in entries if topic == "/daemon/operator"]
    refused = [m for m in ops if m["result"] == "refused"]
    assert len(refused) == 2 and all("token" in m["detail"] for m in refused)
    assert [m["result"] for m in ops if m["action"] == "estop"] == ["accepted", "done"]
    assert not [m for m in ops if m["action"] == "pause"]
    for sysid in (1, 2, 3, 4):
        states = [m["state"] for topic, t, m in entries if topic == "/boat/state" and m["boat"] == sysid]
        assert states[-1] == ESTOP, (sysid, states[-5:])
        motors = [(t, m) for topic, t, m in entries if topic == "/boat/motors" and m["boat"] == sysid]
        t_off, last = motors[-1]                   # recorded on change: thrusters off, and stayed off
        assert not last["left_permille"] and not last["right_permille"], last
        assert t_off <= t_estop_us                 # before the page showed the ESTOP telemetry
        status = [m for topic, t, m in entries if topic == "/station/rx" and m["boat"] == sysid
                  and m["message"] == "FLOTILLA_BOAT_STATUS"]
        assert status[-1]["state"] == ESTOP
