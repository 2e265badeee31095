"""`flotilla report`: a recorded run's figures are the run's own, read back from its MCAP.

The runs are real `flotilla run MISSION --sim --seed S --json` runs (tests/report_runs.py,
made once a session); the report reads only their MCAP files.
"""

import json

import pytest

from ground_station.cli import main
from ground_station.recorder import Record, read_mcap
from ground_station.report import figures as F
from ground_station.report.run import load_run, run_from_record
from report_runs import DIR, cut, fast_run, rewrite, trial_runs


def report_json(capsys, *argv):
    rc = main(["report", *map(str, argv), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


def assert_same_figures(rep, summary):
    assert rep["switches"] == summary["switches"]
    assert rep["switches_per_boat"] == summary["switches_per_boat"]
    assert rep["final_counts"] == summary["final_counts"]
    assert rep["duration_s"] == pytest.approx(summary["duration_s"], rel=1e-9)
    assert rep["paused_s"] == pytest.approx(summary["paused_s"], abs=1e-9)
    for task, ta in summary["time_average"].items():
        assert rep["time_average"][task]["mean"] == pytest.approx(ta["mean"], rel=1e-9), task
        assert rep["time_average"][task]["variance"] == pytest.approx(ta["variance"], rel=1e-9,
                                                                       abs=1e-12), task


@pytest.mark.parametrize("which", ["beta", "nobeta", "transit_aware", "arrivals"])
def test_the_report_gives_the_figures_the_run_printed(capsys, which):
    log, summary = fast_run(which)
    assert summary["switches"] >= 5                     # the fast tank: something to compare
    rep = report_json(capsys, log, "--replicas", 200)
    assert_same_figures(rep, summary)
    assert rep["complete"] and rep["seed"] == summary["seed"]
    assert [s["boat"] for s in rep["switch_log"]] == [m["boat"] for _t, m in
                                                     load_run(log).topic("/daemon/switch")]
    m = rep["model"]
    assert m["beta_from"] == "recorded" and m["exact"]["switches"] > 0
    assert m["window_s"] == pytest.approx(summary["duration_s"], rel=1e-9)
    lo, hi = m["ssa"]["switches"]["range"]
    assert lo < m["exact"]["switches"] < hi
    # the model's band is the run's own prediction (the live status's)
    for task, p in summary["predicted"]["tasks"].items():
        assert m["band"]["tasks"][task]["band"] == pytest.approx(p["band"], rel=1e-9)


def test_the_report_of_a_run_with_operator_actions_gives_its_summary():
    """Pause (time left out), a hold (a boat out of X at that instant), an e-stop and releases:
    the record's X and phases give the summary's time averages, and every action is listed."""
    from test_daemon_ctl import lockstep_run

    world, d, _ = lockstep_run([(3.0, "pause", "all"), (6.0, "resume", "all"), (7.0, "hold", "boat2"),
                                (9.0, "release", "boat2"), (10.0, "estop", "all"),
                                (12.0, "release", "all")])
    run = run_from_record(world.record)
    fig = F.figures(run, run.mission())
    s = d.summary()
    assert s["paused_s"] == pytest.approx(3.0, abs=0.011)
    rep = {"switches": fig["switches"]["total"], "switches_per_boat": fig["switches"]["per_boat"],
           "final_counts": fig["final_counts"], "duration_s": fig["window"]["duration_s"],
           "paused_s": fig["window"]["paused_s"], "time_average": fig["time_average"]}
    assert_same_figures(rep, s)
    ev = [(k, text) for _t, k, text in fig["events"]]
    ops = [text.split(" from ")[0] for k, text in ev if k == "operator"]
    for action in ("pause all", "resume all", "hold boat2", "release boat2", "estop all", "release all"):
        assert action in ops, (action, ops)
    assert [k for k, _ in ev].count("paused") == 1
    assert {text.split(":")[0] for k, text in ev if k == "failsafe" and "ESTOP" in text} == \
        {"boat1", "boat2", "boat3", "boat4"}


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8])
def test_a_file_cut_short_reports_up_to_its_last_whole_record(capsys, fraction):
    log, summary = fast_run("nobeta")
    part = cut(log, DIR / f"cut-{fraction}.mcap", fraction)
    kept = read_mcap(part)
    assert 0 < len(kept) < len(read_mcap(log))
    last_us = max(t for _tp, t, _m in kept)
    rep = report_json(capsys, part, "--replicas", 0)
    assert not rep["complete"] and rep["last_record_s"] == pytest.approx(last_us / 1e6)
    full = [(t, m) for t, m in load_run(log).topic("/daemon/switch")]
    expect = [m["boat"] for t, m in full if t <= last_us]
    assert [s["boat"] for s in rep["switch_log"]] == expect[: len(rep["switch_log"])]
    assert len(expect) - len(rep["switch_log"]) <= 1    # at most one recorded in the lost tail
    win = rep["window"]
    assert win["end_s"] == pytest.approx(last_us / 1e6) and not win["finished"]
    assert sum(v["mean"] for v in rep["time_average"].values()) == pytest.approx(4.0)
    out = main(["report", str(part), "--replicas", "0"])
    assert out == 0 and "CUT SHORT" in capsys.readouterr().out


def test_a_recording_from_before_the_config_record_still_reports(capsys, tmp_path):
    """Backward compatible: without /daemon/config (and the replay records) the mission
    comes from the metadata's path and the figures are the same."""
    log, summary = fast_run("beta")
    old = rewrite(log, tmp_path / "old.mcap", lambda es: [e for e in es if e[0] not in (
        "/daemon/config", "/daemon/alloc", "/daemon/fleet")])
    rep = report_json(capsys, old, "--replicas", 0)
    assert_same_figures(rep, summary)
    assert rep["model"]["beta_from"] == "mission"


def test_several_runs_give_the_trial_tables(capsys):
    runs = trial_runs()
    out = report_json(capsys, *[log for log, _ in runs], "--replicas", 400)
    settings = {s["beta"]: s for s in out["settings"]}
    assert set(settings) == {"beta = 0", "beta = 0.005"}
    for beta, missions in (("beta = 0", "tank_experiment_nobeta"), ("beta = 0.005", "tank_experiment")):
        s = settings[beta]
        own = [summ["switches"] for log, summ in runs if summ["log"] in s["files"]]
        assert s["trials"] == 2 and s["mission"] == missions
        assert s["switches"] == own and s["switches_mean"] == pytest.approx(sum(own) / 2)
        lo, hi = s["model_mean_of_trials_range"]
        one = s["model_one_trial_range"]
        assert one[0] <= lo < s["model_switches"] < hi <= one[1]     # a mean of 2 spreads less
    assert settings["beta = 0"]["paper_five_trial_mean"] == 25.4
    assert settings["beta = 0.005"]["paper_five_trial_mean"] == 15.6
    # the model of a 30 s window from [4, 0, 0, 0]: fewer switches with beta
    assert settings["beta = 0.005"]["model_switches"] < settings["beta = 0"]["model_switches"]
    assert main(["report", *[str(log) for log, _ in runs], "--replicas", "100"]) == 0
    text = capsys.readouterr().out
    assert "paper (5 trials)" in text and "25.4" in text and "15.6" in text


def test_plots_are_written_with_units_on_every_axis(capsys, monkeypatch, tmp_path):
    import ground_station.report.plots as P

    seen = {}
    real = P.save_figure

    def label(ax, which):
        """The axis's own label, else a label of an axis it shares that axis with."""
        own = getattr(ax, f"get_{which}label")()
        if own:
            return own
        shared = getattr(ax, f"get_shared_{which}_axes")().get_siblings(ax)
        return next((getattr(a, f"get_{which}label")() for a in shared
                     if getattr(a, f"get_{which}label")()), "")

    def keep(fig, path, option, dpi=100):
        axes = [ax for ax in fig.axes if ax.get_visible()]
        # a colorbar has one axis that means something: its long one (the label set)
        seen[path.name] = [("task" if hasattr(ax, "_colorbar") else label(ax, "x"), label(ax, "y"))
                           for ax in axes]
        assert fig.get_size_inches()[0] <= 3.5            # one column
        real(fig, path, option, dpi)

    monkeypatch.setattr(P, "save_figure", keep)
    log, _ = fast_run("beta")
    assert main(["report", str(log), "--replicas", "50", "--plot-dir", str(tmp_path / "figs")]) == 0
    names = {"switches.png", "occupancy.png", "trajectories.png", "time_average.png", "travel.png",
             "link.png"}
    assert set(seen) == names
    assert {p.name for p in (tmp_path / "figs").iterdir()} == names
    assert all((tmp_path / "figs" / n).stat().st_size > 10_000 for n in names)
    for name, labels in seen.items():
        for x, y in labels:
            # every axis a reader needs names its unit: "... (s)", "(boats)", "(m)", ...
            for v in (x, y):              # categories (tasks) have no unit
                assert v in ("task", "task pair") or ("(" in v and v.endswith(")")), (name, v)
    assert "plot " in capsys.readouterr().out


def test_bad_input_is_one_line_exit_2(capsys, tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    empty = tmp_path / "hil_only.mcap"
    rec = Record()
    rec.add("/events", 0, kind="boat_boot", boat="boat1")
    rec.write_mcap(str(empty))
    for path, words in ((tmp_path / "missing.mcap", "no such file"),
                        (text, "not an MCAP file"), (empty, "no daemon records")):
        for cmd in ("report", "replay"):
            assert main([cmd, str(path)]) == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and words in err and str(path) in err, err
    assert main(["report", str(fast_run("beta")[0]), "--replicas", "-1"]) == 2
    assert "--replicas" in capsys.readouterr().err


def test_help_teaches(capsys):
    for cmd in ("report", "replay"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        out = capsys.readouterr().out
        assert "Examples:" in out and f"flotilla {cmd} runs/" in out
