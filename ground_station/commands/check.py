"""``flotilla check MISSION...``: validate mission files, print a summary of each."""

from ..mission.loader import load_mission

NAME = "check"
HELP = "validate mission files and print a short summary of each"
DESCRIPTION = """\
Validate one or more mission files (the schema is in docs/missions.md) and
print a short summary of each good one: tasks, graph, team size, initial and
target allocation, where the gains come from, the beta rule and the duration.

Each radio's link budget (flotilla link-budget) is one line: its boats, its
UART load and air time at the mission's pose rate, and whether it fits. A
mission with a radios list refuses a radio over its budget (an error at its
entry); a mission with the one radio section is only flagged (DOES NOT FIT).

Nothing is simulated or sent anywhere. The first bad file stops the check with
one line on stderr, FILE:LINE: field: problem, and exit status 2.

Examples:
  flotilla check config/missions/tank_experiment.yaml
  flotilla check config/missions/*.yaml
"""


def add_arguments(parser):
    parser.add_argument("missions", nargs="+", metavar="MISSION", help="mission YAML file(s)")


def _vec(values):
    return "[" + ", ".join(str(int(v)) for v in values) + "]"


def _beta(mission):
    if mission.beta is None:
        return f"{mission.beta_rule} (designed by flotilla design)"
    names = mission.task_names
    values = {float(mission.beta[i, j]) for i, j in mission.edges}
    if len(values) <= 1:
        b = values.pop() if values else 0.0
        return f"{mission.beta_rule}: {b:g} 1/(s*robot) on every edge"
    per_edge = ", ".join(f"{names[i]}-{names[j]} {mission.beta[i, j]:g}" for i, j in mission.edges)
    return f"{mission.beta_rule}: {per_edge} 1/(s*robot)"


def summary(mission):
    """The lines printed for one good mission."""
    names = mission.task_names
    edges = " ".join(f"{names[i]}-{names[j]}" for i, j in mission.edges)
    team = f"N={mission.n_robots}"
    if mission.boats:
        team += " boats " + " ".join(b.name for b in mission.boats)
    if mission.gain_source == "designed":
        d = mission.gain_design
        gains = (f"designed ({d.method}; residual {d.residual:.3g} robots/s, "
                 f"convergence rate {d.convergence_rate:.3g} 1/s)")
    else:
        gains = "explicit (as given in the file)"
    return [
        f"{mission.source}: ok: {mission.name} (site {mission.site})",
        f"  tasks     {mission.n_tasks}: {' '.join(names)}",
        f"  edges     {len(mission.edges)}: {edges}",
        f"  team      {team}",
        f"  initial   {_vec(mission.initial)}",
        f"  target    {_vec(mission.target)}",
        f"  gains     {gains}",
        f"  beta      {_beta(mission)}",
        f"  duration  {mission.duration_s:g} s",
    ] + radio_lines(mission)


def radio_lines(mission):
    """One line per radio: its port, channel, boats and link budget."""
    from ..mission.radios import BUDGET_SAMPLE_FRAMES, radio_budgets

    out = []
    for k, (r, b) in enumerate(zip(mission.radio_list,
                                   radio_budgets(mission, sample_frames=BUDGET_SAMPLE_FRAMES))):
        up, down = b["directions"]["uplink"]["load"], b["directions"]["downlink"]["load"]
        out.append(f"  radio {k}   {r['port']} channel {r['channel']} {r['baud']} baud: "
                   f"{b['n_boats']} boats, uplink {100 * up:.1f} %, downlink {100 * down:.1f} %, "
                   f"air {100 * b['air']['time_per_s']:.1f} % at {b['pose_rate_hz']:g} Hz pose: "
                   + ("fits" if b["fits"] else f"DOES NOT FIT (at most {b['largest_fleet']} boats)"))
    return out


def run(args):
    for path in args.missions:
        mission = load_mission(path)  # MissionError -> one line on stderr, exit 2 (cli.main)
        print("\n".join(summary(mission)), flush=True)
    return 0
