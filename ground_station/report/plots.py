"""The report's figures (``flotilla report --plot-dir DIR``): matplotlib, Agg, column width.

Each figure is 3.4 inches wide (one column of a two-column paper) at 300 dpi,
8-point type, units on every axis:

* ``switches.png``: switches over time (all boats, and each boat);
* ``occupancy.png``: X per task over time, the target, the model's stationary
  band (mean +- 2 sd) and the run's time average; paused time shaded;
* ``trajectories.png``: the tank from above, each boat's mocap track coloured
  by time, the tasks' capture circles;
* ``time_average.png``: the run's time-averaged mean, variance and RV per task
  against the model's expectation over the same window and one run's 95 % range;
* ``travel.png``: travel times (go command to arrival), per pair of tasks;
* ``link.png``: mocap rate and radio load over time, lost frames and failed
  transmissions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plotting import check_plot_dir, pyplot, save_figure

WIDTH_IN = 3.4
MAX_BOAT_LINES = 8        # more boats: switches.png shows the fleet's line only
DPI = 300
RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 6,
      "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.0}


def _shade_pauses(ax, win):
    for a, b in (win or {}).get("pauses", []):
        ax.axvspan(a, b, color="0.85", lw=0)


def _switches(plt, fig_data, mission):
    sw = fig_data["switches"]
    win = fig_data["window"]
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 2.3))
    t0 = win["start_s"] if win else 0.0
    t1 = win["end_s"] if win else t0
    times = np.array(sw["times_s"])
    ax.step(np.r_[t0, times, t1] - t0, np.r_[0, np.arange(1, len(times) + 1), len(times)],
            where="post", color="k", label=f"all boats ({sw['total']})")
    if len(sw["per_boat"]) <= MAX_BOAT_LINES:     # a line a boat while they stay readable
        for boat in sw["per_boat"]:
            bt = np.array([t for t, b, _s, _d in sw["list"] if b == boat])
            ax.step(np.r_[t0, bt, t1] - t0, np.r_[0, np.arange(1, len(bt) + 1), len(bt)],
                    where="post", label=f"{boat} ({len(bt)})")
    ax.set_xlabel("time since the start (s)")
    ax.set_ylabel("switches (count)")
    ax.legend(ncol=2, frameon=False)
    fig.tight_layout(pad=0.3)
    return fig


def _occupancy(plt, fig_data, mission, model):
    names = mission.task_names
    win = fig_data["window"]
    t0 = win["start_s"] if win else 0.0
    m = len(names)
    cols = 1 if m == 1 else (2 if m <= 6 else 3)
    rows = -(-m // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(WIDTH_IN, (1.25 if cols < 3 else 1.0) * rows + 0.5),
                             sharex=True,
                             sharey=True, squeeze=False)
    t, x = fig_data["_counts"]
    end = win["end_s"] if win else (t[-1] if len(t) else 0.0)
    # X over the window: the value at the start, then each change up to the end
    k0 = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
    keep = np.arange(len(t)) > k0
    keep &= t <= end
    ts = np.r_[t0, t[keep], end] - t0
    band = (model or {}).get("band")
    for k, ax in enumerate(axes.flat):
        if k >= m:
            ax.set_visible(False)
            continue
        name = names[k]
        _shade_pauses(ax, {"pauses": [[a - t0, b - t0] for a, b in (win or {}).get("pauses", [])]})
        if band is not None:
            lo, hi = band["tasks"][name]["band"]
            ax.axhspan(lo, hi, color="tab:blue", alpha=0.15, lw=0, label="model band (±2 sd)")
        if len(t):
            xs = np.r_[x[k0, k], x[keep, k]]
            ax.step(ts, np.r_[xs, xs[-1:]], where="post", color="k", label="X")
        ax.axhline(mission.target[k], color="tab:red", ls="--", label="target")
        ta = fig_data["time_average"][name]["mean"]
        ax.axhline(ta, color="tab:green", ls=":", label="time average")
        ax.set_title(name, pad=2)
        if k % cols == 0:
            ax.set_ylabel("boats (count)")
        if k + cols >= m:                      # the lowest panel of its column
            ax.set_xlabel("time since the start (s)" if cols < 3 else "time (s)")
            ax.xaxis.set_tick_params(labelbottom=True)
    axes.flat[0].set_ylim(bottom=0)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=4, frameon=False, fontsize=6)
    fig.tight_layout(pad=0.3, rect=(0, 0, 1, 1 - 0.3 / fig.get_size_inches()[1]))
    return fig


def _trajectories(plt, fig_data, mission, pose_table):
    from matplotlib.patches import Circle

    win = fig_data["window"]
    t0 = win["start_s"] if win else 0.0
    t1 = win["end_s"] if win else None
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 2.8))
    sc = None
    markers = "o^sDvP*X"
    for k, b in enumerate(mission.boats):
        p = pose_table.get(b.rigid_body_id)
        if p is None or not len(p):
            continue
        sel = p[:, 0] >= t0
        if t1 is not None:
            sel &= p[:, 0] <= t1
        p = p[sel][::4]                      # 30 points a second at 120 Hz: plenty
        if not len(p):
            continue
        sc = ax.scatter(p[:, 1], p[:, 2], c=p[:, 0] - t0, s=0.6, cmap="viridis", lw=0,
                        vmin=0, vmax=(t1 - t0) if t1 else None)
        ax.plot(p[0, 1], p[0, 2], markers[k % len(markers)], color="k", ms=3, mfc="none",
                label=f"{b.name} start")
    for task in mission.tasks:
        x, y = task.position_m
        ax.add_patch(Circle((x, y), fig_data["capture_radius_m"], fill=False, ls="--", lw=0.6,
                            color="0.4"))
        ax.annotate(task.name, (x, y), ha="center", va="center", fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if sc is not None:
        cb = fig.colorbar(sc, ax=ax, fraction=0.05, pad=0.02)
        cb.set_label("time since the start (s)")
    ax.legend(frameon=False, loc="best", markerscale=1.0)
    fig.tight_layout(pad=0.3)
    return fig


def _time_average(plt, fig_data, mission, model):
    names = mission.task_names
    ssa = (model or {}).get("ssa")
    fig, axes = plt.subplots(1, 3, figsize=(WIDTH_IN, 1.9))
    x = np.arange(len(names))
    for ax, (q, label) in zip(axes, (("mean", "mean (boats)"), ("variance", "variance (boats²)"),
                                     ("relative_variance", "RV (boats)"))):
        run = [fig_data["time_average"][n][q] for n in names]
        run = [np.nan if v is None else v for v in run]
        if ssa is not None:
            e = [ssa["tasks"][n][q] for n in names]
            r = np.array([ssa["tasks"][n][f"{q}_range"] for n in names])
            ax.errorbar(x, e, yerr=[np.array(e) - r[:, 0], r[:, 1] - np.array(e)], fmt="_",
                        color="tab:blue", capsize=2, label="model E, 95 % one run")
        ax.plot(x, run, "ko", ms=3, label="this run")
        ax.set_xticks(x, names)
        ax.set_xlabel("task")
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=2, frameon=False, fontsize=6)
    fig.tight_layout(pad=0.3, rect=(0, 0, 1, 0.9))
    return fig


def _travel(plt, fig_data, mission):
    tr = fig_data["travel"]
    fig, axes = plt.subplots(1, 2, figsize=(WIDTH_IN, 1.9))
    d = [leg[2] - leg[1] for leg in tr["legs"] if leg[2] is not None]
    if d:
        axes[0].hist(d, bins=min(20, max(5, len(d))), color="0.5")
    axes[0].set_xlabel("travel time (s)")
    axes[0].set_ylabel("arrivals (count)")
    pairs = tr["by_pair"]
    if pairs:
        k = list(pairs)
        axes[1].barh(range(len(k)), [pairs[p]["mean_s"] for p in k], color="0.5")
        axes[1].plot([pairs[p]["max_s"] for p in k], range(len(k)), "k|", label="max")
        axes[1].set_yticks(range(len(k)), k)
        axes[1].legend(frameon=False)
    axes[1].set_xlabel("mean travel time (s)")
    axes[1].set_ylabel("task pair")
    fig.tight_layout(pad=0.3)
    return fig


def _link(plt, fig_data, mission):
    s = fig_data["link"]["series"]
    win = fig_data["window"]
    t0 = win["start_s"] if win else 0.0
    t = np.array(s["t_s"]) - t0
    fig, axes = plt.subplots(3, 1, figsize=(WIDTH_IN, 3.2), sharex=True)
    axes[0].plot(t, [np.nan if v is None else v for v in s["mocap_hz"]], "k")
    nominal = float(mission.mocap.get("rate_hz", 120.0))
    axes[0].axhline(nominal, color="0.6", ls="--", lw=0.6)
    axes[0].set_ylim(0, 1.25 * nominal)           # no offset notation around a steady rate
    axes[0].set_ylabel("mocap (Hz)")
    axes[1].plot(t, s["bytes_out_per_s"], label="out")
    axes[1].plot(t, s["bytes_in_per_s"], label="in")
    axes[1].set_ylabel("UART (B/s)")
    axes[1].legend(frameon=False, ncol=2)
    axes[2].step(t, s["mocap_frames_lost"], where="post", label="mocap frames lost")
    axes[2].step(t, s["tx_failures"], where="post", label="TX failures")
    axes[2].step(t, s["no_ack"], where="post", label="no-ACK reports")
    axes[2].set_ylim(bottom=0, top=max(1.0, *[max(s[k]) for k in
                                              ("mocap_frames_lost", "tx_failures", "no_ack")
                                              if s[k] and None not in s[k]]) * 1.1)
    axes[2].set_ylabel("total (count)")
    axes[2].set_xlabel("time since the start (s)")
    axes[2].legend(frameon=False, fontsize=5)
    fig.tight_layout(pad=0.3)
    return fig


def write_plots(fig_data, mission, model, pose_table, directory, prefix=""):
    """Write the figures into ``directory``; returns their paths."""
    plt = pyplot()
    check_plot_dir(directory, "--plot-dir")
    d = Path(directory)
    out = []
    with plt.rc_context(RC):
        for name, make in (("switches", lambda: _switches(plt, fig_data, mission)),
                           ("occupancy", lambda: _occupancy(plt, fig_data, mission, model)),
                           ("trajectories", lambda: _trajectories(plt, fig_data, mission, pose_table)),
                           ("time_average", lambda: _time_average(plt, fig_data, mission, model)),
                           ("travel", lambda: _travel(plt, fig_data, mission)),
                           ("link", lambda: _link(plt, fig_data, mission))):
            fig = make()
            path = d / f"{prefix}{name}.png"
            save_figure(fig, path, "--plot-dir", dpi=DPI)
            out.append(str(path))
    return out
