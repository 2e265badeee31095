"""``flotilla check MISSION...``: validate mission files, print a summary of each."""

from ..mission.loader import load_mission

NAME = "check"
HELP = "validate mission files and print a short summary of each"
DESCRIPTION = """\
Validate one or more mission files (the schema is in docs/missions.md) and
print a short summary of each good one: tasks, graph, team size, initial and
target allocation, where the gains come from, the beta rule and the duration.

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
    ]


def run(args):
    for path in args.missions:
        mission = load_mission(path)  # MissionError -> one line on stderr, exit 2 (cli.main)
        print("\n".join(summary(mission)), flush=True)
    return 0
