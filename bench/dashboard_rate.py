"""The live dashboard's update rate at 50 boats, measured in a real browser.

Two parts, both with Debian's headless Chromium on the page (tests/browser.py):

1. The page alone: snapshots of a 50-boat lockstep run (hil_fleet50, recorded
   in this process first) replayed through the dashboard's own server at 20
   and at 60 a second: does the page receive and draw every one?
3. The daemon's cost: the same 50-boat lockstep run, as fast as it goes, with
   and without the dashboard as its progress callback (its server running),
   interleaved; CPU seconds of this process.
2. The whole thing: `flotilla run config/missions/hil_fleet50.yaml --sim --dashboard` (paced at the
wall clock, host agents) and Debian's headless Chromium on the page
(tests/browser.py). Once the mission has started, for WINDOW_S seconds of wall
time: the updates the page received and drew per second (the target is 20),
snapshots it never saw (sequence gaps: the server sends only the newest to a
slow page), the page's own time per update (drawing the tank, the plot and,
five times a second, the tables), the daemon's cost of building a snapshot
(its --json summary), how far the 50-boat simulation fell behind the wall
clock, the machine's load, and the CPU seconds of the daemon process.

    .venv/bin/python bench/dashboard_rate.py [--window 15]
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.browser import RunChild, chromium_page, wait_until  # noqa: E402

FLEET50 = ROOT / "config/missions/hil_fleet50.yaml"


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


READ = ("[window.flotilla.updates, window.flotilla.drawn, window.flotilla.seqGaps, "
        "window.flotilla.busyMs, window.flotilla.state ? window.flotilla.state.t_s : 0, "
        "window.flotilla.lastSeq]")


def recorded_snapshots(n=100):
    """``n`` snapshots 50 ms of simulated time apart from a 50-boat lockstep run after its start,
    and the page's static part."""
    from ground_station.commands.run import run_sim
    from ground_station.dashboard.snapshot import Snapshotter, mission_info
    from ground_station.mission.loader import load_mission

    snaps, hold = [], {}

    def progress(t_s, st):
        if "s" not in hold:
            hold["s"], hold["k"] = Snapshotter(st), 0
        hold["k"] += 1
        if st.started_s is not None and hold["k"] % 5 == 0 and len(snaps) < n:
            snaps.append(hold["s"].snapshot())
        hold["st"] = st

    run_sim(load_mission(FLEET50), seed=1, progress=progress, stop=lambda: len(snaps) >= n)
    info = mission_info(hold["st"])
    info["info_version"] = 0
    return snaps, info, hold["s"]


def page_alone(tmp, rates=(20.0, 60.0), window_s=8.0):
    """Replay recorded snapshots through the dashboard's server at each rate; print what the
    page received and drew."""
    from ground_station.dashboard.server import Dashboard

    t0 = time.process_time()
    snaps, info, snapper = recorded_snapshots()
    print(f"page alone: {len(snaps)} snapshots of {len(info['boats'])} boats recorded "
          f"({time.process_time() - t0:.1f} s CPU), replayed through the server")
    with Dashboard(port=0) as dash:
        dash.mission, dash.snapshotter = json.dumps(info), snapper
        with chromium_page(tmp / "profile-alone") as page:
            page.goto(dash.url)
            seq = 0
            for rate in rates:
                period = 1.0 / rate
                u0, d0, g0, b0, _, _ = page.evaluate(READ)
                t_start = time.monotonic()
                sent = 0
                while time.monotonic() - t_start < window_s:
                    seq += 1
                    snap = dict(snaps[seq % len(snaps)], seq=seq, info_version=0)
                    dash._loop.call_soon_threadsafe(dash._publish, snap)
                    sent += 1
                    time.sleep(max(0.0, t_start + sent * period - time.monotonic()))
                time.sleep(0.3)
                u1, d1, g1, b1, _, _ = page.evaluate(READ)
                wall = time.monotonic() - t_start - 0.3
                print(f"  {rate:.0f}/s sent ({sent}): page received {(u1 - u0) / wall:.1f}/s, "
                      f"drew {(d1 - d0) / wall:.1f}/s, {g1 - g0} skipped, "
                      f"{(b1 - b0) / max(u1 - u0, 1):.2f} ms of page time per update "
                      f"(load average {os.getloadavg()[0]:.1f})")


def loop_cost(pairs=2, duration_s=2.0):
    """CPU seconds of a 50-boat lockstep run without and with the dashboard (server up): of
    the loop's own thread, and of the whole process (the server's thread and the thread that
    solves the model's band once, which the terminal status also does, on the loop)."""
    from ground_station.commands.run import run_sim
    from ground_station.dashboard.server import Dashboard
    from ground_station.mission.loader import load_mission

    mission = load_mission(FLEET50)
    out = {"without": [], "with": []}
    for _ in range(pairs):
        for kind in ("without", "with"):
            dash = Dashboard(port=0).start() if kind == "with" else None
            t0, p0 = time.thread_time(), time.process_time()
            run_sim(mission, seed=1, duration_s=duration_s, progress=dash)
            if dash is not None:
                while dash._prediction._thread.is_alive():
                    time.sleep(0.05)
                snaps = dash.published
                dash.close()
            out[kind].append((time.thread_time() - t0, time.process_time() - p0))
    fmt = lambda k, i: " ".join(f"{v[i]:.2f}" for v in out[k])
    mean = lambda k, i: sum(v[i] for v in out[k]) / pairs
    print(f"daemon loop cost: 50-boat lockstep run ({duration_s:g} s of allocation, as fast as it goes; "
          f"load average {os.getloadavg()[0]:.1f}), CPU s without / with the dashboard "
          f"({snaps} snapshots in the last run):")
    print(f"  the loop's thread: {fmt('without', 0)} / {fmt('with', 0)}: ratio "
          f"{mean('with', 0) / mean('without', 0):.3f}")
    print(f"  the whole process: {fmt('without', 1)} / {fmt('with', 1)}: ratio "
          f"{mean('with', 1) / mean('without', 1):.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=15.0, help="seconds measured in the HIL run (15)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="flotilla-dashboard-bench-"))
    page_alone(tmp)
    loop_cost()
    run = RunChild(FLEET50, "--seed", "1", "--duration", str(args.window + 15), "--json",
                   "--log", tmp / "run.mcap", timeout_s=120)
    try:
        with chromium_page(tmp / "profile") as page:
            page.goto(run.url)
            page.wait_for_function("window.flotilla.state && window.flotilla.state.phase === 'running'",
                                   timeout=120_000)
            n_boats = len(page.evaluate("window.flotilla.mission.boats"))
            time.sleep(2.0)                        # past the start's burst of go commands
            read = READ
            load0, c0, t0 = os.getloadavg()[0], cpu_s(run.proc.pid), time.monotonic()
            u0, d0, g0, b0, s0, q0 = page.evaluate(read)
            time.sleep(args.window)
            u1, d1, g1, b1, s1, q1 = page.evaluate(read)
            wall, c1, load1 = time.monotonic() - t0, cpu_s(run.proc.pid), os.getloadavg()[0]
            page.screenshot(path=str(tmp / "dashboard50.png"), full_page=True)
        rc, out = run.stop(timeout_s=120)
        summary = json.loads(out) if rc == 0 and out.strip() else {}
    finally:
        run.kill()
    upd = u1 - u0
    print(f"HIL run: dashboard at {n_boats} boats, {wall:.1f} s of wall time (load average {load0:.1f} -> {load1:.1f}, "
          "2 cores)")
    print(f"  page: {upd / wall:.1f} updates/s received, {(d1 - d0) / wall:.1f} drawn/s "
          f"(target 20); {q1 - q0} snapshots published, {g1 - g0} sequence gaps")
    print(f"  page time per update: {(b1 - b0) / max(upd, 1):.2f} ms")
    print(f"  simulated time advanced {s1 - s0:.1f} s in {wall:.1f} s of wall time "
          f"({(s1 - s0) / wall:.2f}x real time)")
    d = summary.get("dashboard", {})
    rt = summary.get("realtime", {})
    print(f"  daemon: snapshot build {d.get('build_cpu_ms_mean')} ms of CPU mean over {d.get('snapshots')} snapshots; "
          f"CPU {c1 - c0:.1f} s in the window ({100 * (c1 - c0) / wall:.0f}% of a core); "
          f"late steps {rt.get('overruns')}, max lag {rt.get('max_lag_s')} s")
    print(f"  screenshot {tmp / 'dashboard50.png'}")


if __name__ == "__main__":
    main()
