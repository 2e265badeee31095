"""The tank experiment on the daemon in the HIL, next to the paper and the exact model.

Trials: ``flotilla run MISSION --sim`` (``ground_station.commands.run.run_sim``),
seeds 1..n, for the paper's tank experiment without beta, with the paper's
beta = 0.005 and with ``beta: auto`` (config/missions/tank_experiment*.yaml),
on the firmware (simavr) and MicroPython agents; and, with host agents, the
default (commanded counting, every boat eligible) against ``--transit-aware``
and ``--policy arrivals``. Every trial gives its switches, its allocation
(time-averaged mean and variance per task, final counts) and what the record
shows about travel: each go command's transit (from the command to the first
pose inside the capture radius of its task) and the switches issued to a boat
that had not reached its previous task yet (re-tasked in transit).

The model's side is computed, never copied: the exact master equation
(``ground_station.model.master``) for the expected switches over the mission
and the expected time-averaged mean, the law at the end (P(X = Xd)), and an
exact SSA ensemble (``ground_station.sim``) for the 95% ranges of what the
HIL reports: one trial's switches, the mean of five trials, one trial's
time-averaged mean and variance per task.

Trials append one JSON object a line to ``--out`` (default
runs/daemon_trials.jsonl) and a trial already there is not run again, so a
long run can be stopped and resumed; the report is printed from the file.

    .venv/bin/python bench/daemon_trials.py                        # everything (about 50 min of CPU)
    .venv/bin/python bench/daemon_trials.py --kinds firmware --trials 5
    .venv/bin/python bench/daemon_trials.py --kinds host --variants all --trials 10
    .venv/bin/python bench/daemon_trials.py --report-only --markdown
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ground_station.commands.run import run_sim  # noqa: E402
from ground_station.daemon.components.allocation import daemon_settings  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.model.master import MasterEquation  # noqa: E402
from ground_station.model.rates import EdgeRates  # noqa: E402
from ground_station.report.figures import travel  # noqa: E402
from ground_station.report.run import run_from_record  # noqa: E402
from ground_station.reproduce.compute import scenario_beta  # noqa: E402

MISSIONS = ROOT / "config" / "missions"
SCENARIOS = {   # key: (mission file, label, the paper's five-trial mean of switches)
    "nobeta": ("tank_experiment_nobeta.yaml", "beta = 0", 25.4),
    "beta": ("tank_experiment.yaml", "beta = 0.005 (paper)", 15.6),
    "auto": ("tank_experiment_auto.yaml", "beta: auto (designed)", None),
}
VARIANTS = {    # key: (counting policy, transit-aware)
    "default": ("commanded", False),
    "transit-aware": ("commanded", True),
    "arrivals": ("arrivals", False),
    "arrivals+transit-aware": ("arrivals", True),
}
MODEL_RUNS = 20000          # SSA replicas for the model's 95% ranges
TRIALS_PER_MEAN = 5         # the paper's five trials


# ---- one trial ---------------------------------------------------------------

def capture_margin_m(mission):
    """The mission's daemon.capture_margin_m (what the fleet calls an arrival)."""
    return daemon_settings(mission)["capture_margin_m"]

def transit_stats(record, mission, started_s, duration_s):
    """Travel as the record shows it: per go command, the seconds from the command to
    the first mocap pose inside the capture radius of its task (what the fleet calls
    an arrival), and the commands given to a boat still travelling to its previous task
    (``flotilla report``'s reading, :func:`ground_station.report.figures.travel`).

    Returns counts and seconds: ``transits`` (switches), ``arrived`` (of them, reached
    before the next command or the end), ``retasked_in_transit``, ``transit_s``
    (mean, median, max of the arrived ones) and ``transit_fraction`` (boat-seconds
    in transit over boat-seconds of the mission).
    """
    win = {"start_s": started_s, "end_s": started_s + duration_s}
    out = travel(run_from_record(record), mission, win,
                 mission.circle_radius_m + capture_margin_m(mission))
    return {k: out[k] for k in ("transits", "arrived", "retasked_in_transit", "transit_s",
                                "transit_fraction")}


def trial(path, kind, seed, policy="commanded", transit_aware=False, duration_s=None, progress=None):
    """One seeded ``flotilla run PATH --sim`` and what it showed (a JSON-able dict)."""
    mission = load_mission(path)
    t0 = time.perf_counter()
    world, daemon = run_sim(mission, seed=seed, agents=kind, duration_s=duration_s, policy=policy,
                            transit_aware=transit_aware, progress=progress)
    wall = time.perf_counter() - t0
    s = daemon.summary()
    if s["started_s"] is None:
        raise RuntimeError(f"{path} {kind} seed {seed}: the mission never started")
    out = {"mission": Path(path).name, "agents": kind, "seed": int(seed), "policy": policy,
           "transit_aware": bool(transit_aware), "wall_s": round(wall, 2)}
    out.update({k: s[k] for k in ("switches", "switches_per_boat", "final_counts", "time_average",
                                  "duration_s", "started_s", "commands")})
    out["travel"] = transit_stats(world.record, mission, s["started_s"], s["duration_s"])
    return out


# ---- the model's side --------------------------------------------------------
def single_run_spread(time_mean, time_sq, level=0.95):
    """Central ``level`` range across SSA replicas of one run's own time-averaged mean and
    variance per task ({"mean": [[lo, hi], ...], "variance": ...}): the statistic of
    ``ground_station.reproduce.compute.single_run_ranges``, at any level."""
    m = np.asarray(time_mean, dtype=float)
    v = np.maximum(np.asarray(time_sq, dtype=float) - m * m, 0.0)
    q = [50 * (1 - level), 50 * (1 + level)]
    return {name: np.percentile(a, q, axis=0).T.tolist() for name, a in (("mean", m), ("variance", v))}


def model(path, runs=MODEL_RUNS, seed=0, duration_s=None, level=0.95):
    """Exact expectations and SSA ranges (central ``level``, 95% by default) for ``path``
    from its X0 over its duration (or ``duration_s``): the statistics the daemon reports."""
    from ground_station.sim import simulate

    mission = load_mission(path)
    T = float(mission.duration_s if duration_s is None else duration_s)
    beta, _ = scenario_beta(mission, "designed" if mission.beta_auto else "mission")
    me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
    p0 = me.point_mass(mission.initial)
    grid = me.transient_grid(p0, T, 241)
    means = grid @ me.states
    tavg = np.trapezoid(means, dx=T / (len(grid) - 1), axis=0) / T
    res = simulate(mission.K, beta, mission.edges, mission.initial, T, runs, seed, points=2)
    sw = res.switches.astype(float)
    groups = sw[: runs // TRIALS_PER_MEAN * TRIALS_PER_MEAN].reshape(-1, TRIALS_PER_MEAN).mean(axis=1)
    spread = single_run_spread(res.time_mean, res.time_sq, level)
    q = [50 * (1 - level), 50 * (1 + level)]
    return {"mission": Path(path).name, "duration_s": T, "n_robots": int(mission.n_robots),
            "beta_edges": {f"{mission.task_names[i]}-{mission.task_names[j]}": float(beta[i, j])
                           for i, j in mission.edges},
            "expected_switches": me.expected_switches(p0, T),
            "scaled_switches": lambda c: me.expected_switches(p0, T * c),   # every rate x c
            "level": level,
            "switches_one_trial_range": np.percentile(sw, q).tolist(),
            "switches_five_trial_mean_range": np.percentile(groups, q).tolist(),
            "switches_sd": float(sw.std(ddof=1)),
            "time_average_mean": dict(zip(mission.task_names, tavg.tolist())),
            "time_average_mean_range": dict(zip(mission.task_names, spread["mean"])),
            "time_average_variance_mean": dict(zip(mission.task_names, np.maximum(
                res.time_sq - res.time_mean ** 2, 0).mean(axis=0).tolist())),
            "time_average_variance_range": dict(zip(mission.task_names, spread["variance"])),
            "final_mean": dict(zip(mission.task_names, means[-1].tolist())),
            "p_final_at_target": float(grid[-1][me.index(mission.target)])}


# ---- bookkeeping -------------------------------------------------------------
def key_of(r):
    return (r["mission"], r["agents"], r["policy"], r["transit_aware"], r["seed"])


def load_results(path):
    """The trials in a JSON-lines file, each setting and seed once (two processes sharing a
    file may both have run the last one)."""
    if not Path(path).exists():
        return []
    out = {}
    with open(path) as fh:
        for line in fh:
            if line.strip():
                r = json.loads(line)
                out.setdefault(key_of(r), r)
    return list(out.values())


def plan(kinds, variants, trials, scenarios):
    """(scenario, kind, variant, seed) in an order where a partial run covers every scenario."""
    out = []
    for kind in kinds:
        for v in (variants if kind == "host" else ["default"]):
            for seed in range(1, trials + 1):
                for sc in scenarios:
                    out.append((sc, kind, v, seed))
    return out


def run_plan(todo, out_path, duration_s=None):
    """Run the trials of ``todo`` not yet in ``out_path`` (read again before each one, so
    two processes can share a file working from its two ends: see --reverse)."""
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    for n, (sc, kind, v, seed) in enumerate(todo, 1):
        policy, aware = VARIANTS[v]
        path = MISSIONS / SCENARIOS[sc][0]
        if (path.name, kind, policy, aware, seed) in {key_of(r) for r in load_results(out_path)}:
            continue
        t0 = time.perf_counter()

        def progress(t, daemon, _t=[0.0]):
            if time.perf_counter() - _t[0] > 30:
                _t[0] = time.perf_counter()
                print(f"    {sc} {kind} {v} seed {seed}: {t:6.1f} s simulated, "
                      f"{sum(daemon.switches.values())} switches, {time.perf_counter() - t0:5.0f} s wall",
                      flush=True)

        r = trial(path, kind, seed, policy, aware, duration_s, progress)
        with open(out_path, "a") as fh:
            fh.write(json.dumps(r) + "\n")
        print(f"[{n}/{len(todo)}] {sc:<6} {kind:<11} {v:<22} seed {seed}: {r['switches']:3d} switches, "
              f"final {list(r['final_counts'].values())}, {r['travel']['retasked_in_transit']} re-tasked "
              f"in transit, {r['wall_s']:.0f} s wall", flush=True)


# ---- the report ----------------------------------------------------------------
def _fmt_range(r, digits=1):
    return f"[{r[0]:.{digits}f}, {r[1]:.{digits}f}]"


def _mean_sd(v):
    v = np.asarray(v, dtype=float)
    return float(v.mean()), (float(v.std(ddof=1)) if v.size > 1 else math.nan)


def report(results, models, markdown=False):
    """Tables (text or markdown) of the trials against the paper and the model."""
    lines = []
    bar = "|" if markdown else " "

    def row(cells):
        lines.append((bar + bar.join(f" {c} " for c in cells) + bar) if markdown else "  ".join(cells))

    def header(cells):
        row(cells)
        if markdown:
            lines.append("|" + "|".join("---" for _ in cells) + "|")

    by = {}
    for r in results:
        by.setdefault((r["mission"], r["agents"], r["policy"], r["transit_aware"]), []).append(r)
    lines.append("Switches in 240 s (default: commanded counting, every boat eligible):")
    lines.append("")
    header(["setting", "agents", "trials", "switches mean (sd)", "per trial", "paper (5 trials)",
            "model exact", "model 95%: mean of 5", "model 95%: one trial"])
    for sc, (fname, label, paper) in SCENARIOS.items():
        m = models.get(fname)
        for kind in ("firmware", "micropython", "host"):
            rs = sorted(by.get((fname, kind, "commanded", False), []), key=lambda r: r["seed"])
            if not rs or m is None:
                continue
            mean, sd = _mean_sd([r["switches"] for r in rs])
            row([label, kind, str(len(rs)), f"{mean:.1f} ({sd:.1f})", " ".join(str(r["switches"]) for r in rs),
                 "-" if paper is None else f"{paper:g}", f"{m['expected_switches']:.2f}",
                 _fmt_range(m["switches_five_trial_mean_range"]), _fmt_range(m["switches_one_trial_range"], 0)])
    if {"nobeta", "beta"} <= {k for k, v in SCENARIOS.items() if v[0] in models}:
        nb, b = models[SCENARIOS["nobeta"][0]], models[SCENARIOS["beta"][0]]
        c = SCENARIOS["nobeta"][2] / nb["expected_switches"]
        lines.append("")
        lines.append(f"The paper's counts against the model's: x{c:.3f} without beta, "
                     f"x{SCENARIOS['beta'][2] / b['expected_switches']:.3f} with beta. One time factor "
                     f"c = {c:.3f} (every rate x c, or a {240 * c:.0f} s run) that gives the paper's "
                     f"{SCENARIOS['nobeta'][2]:g} without beta gives {b['scaled_switches'](c):.2f} with beta "
                     f"(paper {SCENARIOS['beta'][2]:g}).")
    lines.append("")
    lines.append("Allocation reached (mean over trials of each trial's time-averaged mean and variance "
                 "per task over the 240 s; final counts summed over trials), against the model:")
    lines.append("")
    header(["setting", "agents", "task", "time-avg mean", "model E", "model 95% one trial",
            "time-avg variance", "model E", "model 95% one trial", "final (sum)", "model E final (x trials)"])
    for sc, (fname, label, _) in SCENARIOS.items():
        m = models.get(fname)
        for kind in ("firmware", "micropython"):
            rs = by.get((fname, kind, "commanded", False), [])
            if not rs or m is None:
                continue
            for task in rs[0]["time_average"]:
                mu = np.mean([r["time_average"][task]["mean"] for r in rs])
                var = np.mean([r["time_average"][task]["variance"] for r in rs])
                fin = sum(r["final_counts"][task] for r in rs)
                row([label, kind, task, f"{mu:.2f}", f"{m['time_average_mean'][task]:.2f}",
                     _fmt_range(m["time_average_mean_range"][task], 2), f"{var:.2f}",
                     f"{m['time_average_variance_mean'][task]:.2f}",
                     _fmt_range(m["time_average_variance_range"][task], 2), str(fin),
                     f"{m['final_mean'][task] * len(rs):.1f}"])
        if m is not None:
            at = [sum(1 for r in by.get((fname, k, "commanded", False), [])
                      if all(v == 1 for v in r["final_counts"].values())) for k in ("firmware", "micropython")]
            lines.append("")
            lines.append(f"{label}: trials ending at the target [1, 1, 1, 1]: firmware {at[0]}, "
                         f"micropython {at[1]}; model P(X(240 s) = target) = {m['p_final_at_target']:.3f}")
            lines.append("")
    lines.append("")
    lines.append("Travel (from the record: go command to the first pose within the capture radius):")
    lines.append("")
    header(["setting", "agents", "variant", "switches", "re-tasked in transit", "transit s mean (max)",
            "boat-time in transit"])
    for sc, (fname, label, _) in SCENARIOS.items():
        for kind in ("firmware", "micropython", "host"):
            for v, (pol, aware) in VARIANTS.items():
                rs = by.get((fname, kind, pol, aware), [])
                if not rs:
                    continue
                sw = sum(r["switches"] for r in rs)
                rt = sum(r["travel"]["retasked_in_transit"] for r in rs)
                tm = [r["travel"]["transit_s"]["mean"] for r in rs if r["travel"]["transit_s"]["mean"]]
                tx = [r["travel"]["transit_s"]["max"] for r in rs if r["travel"]["transit_s"]["max"]]
                fr = np.mean([r["travel"]["transit_fraction"] for r in rs])
                row([label, kind, v, f"{sw / len(rs):.1f}", f"{rt / len(rs):.2f}",
                     f"{np.mean(tm):.1f} ({max(tx):.0f})" if tm else "-", f"{100 * fr:.1f}%"])
    lines.append("")
    lines.append("Counting policy and eligibility in the HIL (host agents), switches in 240 s:")
    lines.append("")
    header(["setting", "variant", "trials", "switches mean (sd)", "model exact (default's law)",
            "max task variance (mean over trials)", "trials ending at target"])
    for sc, (fname, label, _) in SCENARIOS.items():
        m = models.get(fname)
        for v, (pol, aware) in VARIANTS.items():
            rs = by.get((fname, "host", pol, aware), [])
            if not rs or m is None:
                continue
            mean, sd = _mean_sd([r["switches"] for r in rs])
            mv = np.mean([max(t["variance"] for t in r["time_average"].values()) for r in rs])
            at = sum(1 for r in rs if all(c == 1 for c in r["final_counts"].values()))
            row([label, v, str(len(rs)), f"{mean:.1f} ({sd:.1f})", f"{m['expected_switches']:.2f}",
                 f"{mv:.3f}", f"{at}/{len(rs)}"])
    return "\n".join(lines)


EXAMPLE1 = "example1_30.yaml"


def example1_report(results, m, markdown=False):
    """Example 1 at 30 boats: each trial's time-averaged mean and variance per task against
    the model's expectation and its single-run range over the same window from X0."""
    rs = sorted((r for r in results if r["mission"] == EXAMPLE1), key=lambda r: r["seed"])
    if not rs:
        return ""
    lines = [f"Example 1, 30 boats, host agents, {len(rs)} trial(s) of {m['duration_s']:g} s "
             f"(time averages from X0 = [5, 15, 5, 5], the transient included):", ""]
    bar = "|" if markdown else " "

    def row(cells):
        lines.append((bar + bar.join(f" {c} " for c in cells) + bar) if markdown else "  ".join(cells))

    cells = ["task", "time-avg mean per trial", "model E", f"model {100 * m['level']:g}% one run",
             "time-avg variance per trial", "model E", f"model {100 * m['level']:g}% one run"]
    row(cells)
    if markdown:
        lines.append("|" + "|".join("---" for _ in cells) + "|")
    inside = total = 0
    for task in rs[0]["time_average"]:
        mu = [r["time_average"][task]["mean"] for r in rs]
        var = [r["time_average"][task]["variance"] for r in rs]
        lo_m, hi_m = m["time_average_mean_range"][task]
        lo_v, hi_v = m["time_average_variance_range"][task]
        inside += sum(lo_m <= x <= hi_m for x in mu) + sum(lo_v <= x <= hi_v for x in var)
        total += 2 * len(rs)
        row([task, " ".join(f"{x:.2f}" for x in mu), f"{m['time_average_mean'][task]:.2f}",
             _fmt_range((lo_m, hi_m), 2), " ".join(f"{x:.2f}" for x in var),
             f"{m['time_average_variance_mean'][task]:.2f}", _fmt_range((lo_v, hi_v), 2)])
    sw = [r["switches"] for r in rs]
    cmd = [r["commands"] for r in rs]
    lines += ["", f"inside the model's {100 * m['level']:g}% single-run range: {inside} of {total}; "
              f"switches per trial {' '.join(map(str, sw))} against the model's "
              f"{m['expected_switches']:.0f} expected ({_fmt_range(m['switches_one_trial_range'], 0)}); "
              f"commands sent {sum(c['sent'] for c in cmd)}, retries {sum(c['retries'] for c in cmd)}, "
              f"acknowledged {sum(c['acked'] for c in cmd)}, failed {sum(c['failed'] for c in cmd)}; "
              f"re-tasked in transit {sum(r['travel']['retasked_in_transit'] for r in rs)} of "
              f"{sum(r['travel']['transits'] for r in rs)} commands, boat-time in transit "
              f"{100 * np.mean([r['travel']['transit_fraction'] for r in rs]):.0f}%"]
    return "\n".join(lines)


def run_example1(seeds, duration_s, out_path):
    done = {key_of(r) for r in load_results(out_path)}
    for seed in seeds:
        if (EXAMPLE1, "host", "commanded", False, seed) in done:
            continue
        t0 = time.perf_counter()

        def progress(t, daemon, _t=[0.0]):
            if time.perf_counter() - _t[0] > 30:
                _t[0] = time.perf_counter()
                print(f"    example1 seed {seed}: {t:6.1f} s simulated, {sum(daemon.switches.values())} "
                      f"switches, {time.perf_counter() - t0:5.0f} s wall", flush=True)

        r = trial(MISSIONS / EXAMPLE1, "host", seed, duration_s=duration_s, progress=progress)
        with open(out_path, "a") as fh:
            fh.write(json.dumps(r) + "\n")
        print(f"example1 seed {seed}: {r['switches']} switches, {r['wall_s']:.0f} s wall", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--kinds", default="firmware,micropython,host",
                    help="agent kinds for the tank trials, comma separated (firmware,micropython,host; "
                         "none: skip them)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="nobeta,beta,auto")
    ap.add_argument("--variants", default="default,transit-aware,arrivals",
                    help="host agents only: " + ",".join(VARIANTS) + " or all")
    ap.add_argument("--trials", type=int, default=5, help="seeds 1..N per firmware/MicroPython setting (5)")
    ap.add_argument("--host-trials", type=int, default=10, help="seeds per host setting (10)")
    ap.add_argument("--example1", type=int, default=3, metavar="N",
                    help="trials of Example 1 at 30 boats, host agents (3; 0 skips)")
    ap.add_argument("--example1-duration", type=float, default=None, metavar="S",
                    help="seconds per Example 1 trial (default: the mission's, 120)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "daemon_trials.jsonl"),
                    help="trial results, JSON lines (appended; trials already there are not rerun)")
    ap.add_argument("--reverse", action="store_true",
                    help="run the plan from its end (a second process on the same --out)")
    ap.add_argument("--read", nargs="*", default=[], metavar="FILE",
                    help="more result files for the report (from runs with another --out)")
    ap.add_argument("--model-runs", type=int, default=MODEL_RUNS, help="SSA replicas for the model's ranges")
    ap.add_argument("--report-only", action="store_true", help="print the report from the files, run nothing")
    ap.add_argument("--markdown", action="store_true", help="print the report as markdown tables")
    a = ap.parse_args(argv)
    kinds = [k for k in a.kinds.split(",") if k and k != "none"]
    scenarios = [s for s in a.scenarios.split(",") if s]
    variants = list(VARIANTS) if a.variants == "all" else [v for v in a.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants: {v!r} is not one of {', '.join(VARIANTS)}")
    for s in scenarios:
        if s not in SCENARIOS:
            ap.error(f"--scenarios: {s!r} is not one of {', '.join(SCENARIOS)}")
    if not a.report_only:
        print(f"daemon trials: {', '.join(kinds) or 'no tank trials'}; Example 1 x {a.example1}; load average "
              + " ".join(f"{v:.1f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores", flush=True)
        todo = plan([k for k in kinds if k != "host"], ["default"], a.trials, scenarios)
        if "host" in kinds:
            todo += plan(["host"], variants, a.host_trials, scenarios)
        run_plan(todo[::-1] if a.reverse else todo, a.out)
        run_example1(range(1, a.example1 + 1), a.example1_duration, a.out)
    results = [r for f in [a.out, *a.read] for r in load_results(f)]
    t0 = time.perf_counter()
    models = {SCENARIOS[s][0]: model(MISSIONS / SCENARIOS[s][0], a.model_runs) for s in SCENARIOS}
    ex1 = [r for r in results if r["mission"] == EXAMPLE1]
    if ex1:
        models[EXAMPLE1] = model(MISSIONS / EXAMPLE1, max(2000, a.model_runs // 10),
                                 duration_s=ex1[0]["duration_s"])
    print(f"(model: exact master equation and SSA replicas ({a.model_runs} per tank setting), "
          f"{time.perf_counter() - t0:.1f} s)")
    print(report(results, models, markdown=a.markdown))
    if ex1:
        print()
        print(example1_report(results, models[EXAMPLE1], markdown=a.markdown))


if __name__ == "__main__":
    main()
