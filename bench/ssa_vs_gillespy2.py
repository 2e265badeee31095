"""Exact SSA speed: flotilla's simulator against GillesPy2's SSACSolver (C++), same run.

The paper's Example 1 (N = 30, ring 1-2-3-4-1, X0 = [5, 15, 5, 5], printed
gains), 1,000 runs to t = 100 s with 101 output points, with beta = 0 and
with the printed per-task betas (mean of the endpoints per edge, both
directions). GillesPy2 is built once (its one-time C++ compile is not timed);
only its ``run`` is. Its propensities are the same rate function written
with ``((a) + abs(a)) / 2`` (its C++ solvers reject ``max``), and a counter
species that every reaction increments counts its events.

Prints events/s of both, the ratio (target: >= 10x on both cases), and the
stationary mean and variance (t > 10 s) of both next to the exact
master-equation solution. Run: ``make bench`` or ``.venv/bin/python bench/ssa_vs_gillespy2.py``.
"""

import os
import sys
import time
from pathlib import Path

# gillespy2 finds SCons (its C++ build) only on PATH.
os.environ["PATH"] = str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import norm  # noqa: E402

import gillespy2  # noqa: E402
from gillespy2 import SSACSolver  # noqa: E402

from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.model.master import MasterEquation  # noqa: E402
from ground_station.model.rates import EdgeRates  # noqa: E402
from ground_station.sim import simulate, stationary_stats  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "config/missions/paper_example1.yaml"
RUNS = 1000
HORIZON_S = 100.0
POINTS = 101
AFTER_S = 10.0
REPEATS = 2          # best of, for both solvers
SEED = 2024
TARGET_RATIO = 10.0


def gillespy2_model(mission, beta):
    """The ensemble as a GillesPy2 model: one reaction per directed edge, custom propensities."""
    names = mission.task_names
    model = gillespy2.Model(name="flotilla_example1")
    species = [gillespy2.Species(name=n, initial_value=int(v), mode="discrete")
               for n, v in zip(names, mission.initial)]
    counter = gillespy2.Species(name="events", initial_value=0, mode="discrete")
    model.add_species(species + [counter])

    def pos(a):
        return f"(({a})+abs({a}))/2"

    def neg(a):
        return f"(abs({a})-({a}))/2"

    for i, j in mission.edges:
        xi, xj = names[i], names[j]
        k_ji, k_ij, b = (repr(float(v)) for v in (mission.K[j, i], mission.K[i, j], beta[i, j]))
        a_ij = f"({k_ji}*{xi}-{b}*{xi}*{xj})"
        a_ji = f"({k_ij}*{xj}-{b}*{xi}*{xj})"
        model.add_reaction(gillespy2.Reaction(
            name=f"{xi}_to_{xj}", reactants={species[i]: 1}, products={species[j]: 1, counter: 1},
            propensity_function=f"{pos(a_ij)}+{neg(a_ji)}"))
        model.add_reaction(gillespy2.Reaction(
            name=f"{xj}_to_{xi}", reactants={species[j]: 1}, products={species[i]: 1, counter: 1},
            propensity_function=f"{pos(a_ji)}+{neg(a_ij)}"))
    model.timespan(np.linspace(0.0, HORIZON_S, POINTS))
    return model


def run_gillespy2(mission, beta):
    model = gillespy2_model(mission, beta)
    start = time.perf_counter()
    solver = SSACSolver(model=model)
    compile_s = time.perf_counter() - start
    best, results = np.inf, None
    for rep in range(REPEATS):
        start = time.perf_counter()
        results = solver.run(number_of_trajectories=RUNS, seed=SEED + rep)
        best = min(best, time.perf_counter() - start)
    events = int(sum(int(r["events"][-1]) for r in results))
    times = np.asarray(results[0]["time"])
    keep = times > AFTER_S
    samples = np.stack([np.stack([np.asarray(r[n])[keep] for n in mission.task_names], axis=1)
                        for r in results])                  # (R, T, M) robots
    stats = stationary_stats(samples.mean(axis=1), (samples**2).mean(axis=1))
    return {"events": events, "wall_s": best, "compile_s": compile_s,
            "stats": stats, "grid_times": times}


def run_ours(mission, beta, threads):
    best, res = np.inf, None
    for rep in range(REPEATS):
        res = simulate(mission.K, beta, mission.edges, mission.initial, HORIZON_S, RUNS, SEED + rep,
                       points=POINTS, after_s=AFTER_S, threads=threads)
        best = min(best, res.wall_s)
    return {"events": res.events, "wall_s": best, "stats": res.stationary(), "threads": res.threads}


def exact(mission, beta):
    me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
    pi = me.stationary()
    return me.mean(pi), np.diag(me.covariance(pi))


def fmt(v):
    return "[" + ", ".join(f"{x:7.3f}" for x in v) + "]"


def compare(label, st, mean, var, z):
    ok_m = np.all(np.abs(st.mean - mean) <= z * st.mean_stderr)
    ok_v = np.all(np.abs(st.variance - var) <= z * st.variance_stderr)
    print(f"    {label:<22} mean {fmt(st.mean)}  var {fmt(st.variance)}")
    print(f"    {'  minus exact':<22}      {fmt(st.mean - mean)}      {fmt(st.variance - var)}"
          f"  {'agrees' if ok_m and ok_v else 'DISAGREES'} (99% family, |diff| <= {z:.2f} se)")
    return bool(ok_m and ok_v)


def main():
    mission = load_mission(MISSION)
    cores = numba.config.NUMBA_NUM_THREADS
    print(f"Example 1: N={mission.n_robots}, X0={mission.initial.tolist()}, {RUNS} runs to t={HORIZON_S:g} s, "
          f"{POINTS} output points; best of {REPEATS}; {cores} CPU threads available")
    print(f"GillesPy2 {gillespy2.__version__} SSACSolver (C++, one process, single-threaded); "
          "its one-time compile is not timed")
    z = norm.ppf(1 - 0.01 / 16)
    all_ok = True
    for label, beta in (("beta = 0", np.zeros_like(mission.beta)), ("beta as printed", mission.beta)):
        print(f"\n== {label}")
        gp = run_gillespy2(mission, beta)
        ours = run_ours(mission, beta, threads=cores)
        ours1 = run_ours(mission, beta, threads=1)
        gp_rate = gp["events"] / gp["wall_s"]
        rate = ours["events"] / ours["wall_s"]
        rate1 = ours1["events"] / ours1["wall_s"]
        print(f"  GillesPy2 SSACSolver: {gp['events']:>10,} events in {gp['wall_s']:6.3f} s = "
              f"{gp_rate / 1e6:6.2f} M events/s   (compile {gp['compile_s']:.1f} s, not counted)")
        print(f"  flotilla, {ours['threads']} threads:  {ours['events']:>10,} events in {ours['wall_s']:6.3f} s = "
              f"{rate / 1e6:6.2f} M events/s   ratio {rate / gp_rate:5.1f}x")
        print(f"  flotilla, 1 thread:   {ours1['events']:>10,} events in {ours1['wall_s']:6.3f} s = "
              f"{rate1 / 1e6:6.2f} M events/s   ratio {rate1 / gp_rate:5.1f}x")
        met = rate / gp_rate >= TARGET_RATIO
        print(f"  target >= {TARGET_RATIO:g}x GillesPy2 on {ours['threads']} threads: {'met' if met else 'NOT MET'}")
        mean, var = exact(mission, beta)
        print(f"  stationary statistics over t > {AFTER_S:g} s, per task:")
        print(f"    {'exact (master eq.)':<22} mean {fmt(mean)}  var {fmt(var)}")
        ok1 = compare("flotilla (time avg)", ours["stats"], mean, var, z)
        ok2 = compare("GillesPy2 (grid samples)", gp["stats"], mean, var, z)
        all_ok &= met and ok1 and ok2
    print("\nall targets met" if all_ok else "\nSOME TARGETS NOT MET")
    return 0


if __name__ == "__main__":
    sys.exit(main())
