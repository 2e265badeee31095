"""The paper's reported figures, scenario by scenario (Silva, Edwards, Hsieh).

Each :class:`Scenario` names a shipped mission file, which betas to use
(``mission``: as the file gives them, ``zero``: beta = 0, ``designed``:
:func:`ground_station.model.beta_design.design_beta`), what is compared
(``stationary``: long-run mean, variance or RV per task; ``switches``:
expected task switches over the mission from X0) and the paper's figures,
copied from the paper's text (Example 1, Table 1, Experiments section).
Nothing here is fitted to them.
"""

from dataclasses import dataclass, field

PAPER_WINDOW_S = (2.0, 10.0)   # the paper samples one run "for t > 2 s"; its end time is not given: 10 s assumed


@dataclass(frozen=True)
class Scenario:
    key: str                # short identifier, e.g. "table1_n52_paper"
    label: str              # what a reader sees
    mission: str            # file name in config/missions/
    beta: str               # "mission", "zero" or "designed"
    kind: str               # "stationary" or "switches"
    paper: dict = field(default_factory=dict)  # quantity -> list per task (stationary) or number (switches)
    sample: str = ""        # how the paper got its figure
    reasons: tuple = ()     # known structural reasons our numbers differ

    @property
    def quantities(self):
        """What the rows show: the paper's quantities, else Example 1's (mean, variance) or Table 1's (mean, RV)."""
        if self.paper:
            return list(self.paper)
        if self.kind == "switches":
            return ["expected_switches"]
        return ["mean", "variance"] if self.key.startswith("example1") else ["mean", "relative_variance"]


EX1_REASONS = ("Example 1's gains are printed to one decimal, so K's exact stationary mean is "
               "[13.59, 9.16, 5.47, 1.78], not the target [13, 9, 6, 2]",)
T1_REASONS = ("Table 1's gains are not given: ours are designed by eq. 9 (diag(K) <= -1.5, no inflow "
              "into the zero-target tasks t3, t4, so they are empty in the long run)",
              "Table 1's RV is variance / mean (the paper's text says the reverse; its numbers say this)")
TANK_REASONS = ("the model counts every task change of a boat as one instantaneous switch; real boats "
                "take time to transit and may be re-tasked on the way (not modelled)",)

SCENARIOS = (
    Scenario("example1_nobeta", "Example 1, N=30, beta=0", "paper_example1_nobeta.yaml", "mission",
             "stationary",
             {"mean": [12.16, 9.76, 5.18, 2.77], "variance": [5.78, 6.83, 4.20, 1.44]},
             "130 samples of one run, t > 2 s", EX1_REASONS),
    Scenario("example1_beta", "Example 1, N=30, paper's beta", "paper_example1.yaml", "mission",
             "stationary",
             {"mean": [12.26, 9.30, 5.83, 2.60], "variance": [1.06, 1.12, 1.15, 0.45]},
             "130 samples of one run, t > 2 s", EX1_REASONS),
    Scenario("example1_designed", "Example 1, N=30, designed beta", "paper_example1.yaml", "designed",
             "stationary", {}, "", EX1_REASONS),
)

_T1 = {  # N: (beta = 0 figures, beta != 0 figures); E[X] and RV per task
    52: ({"mean": [24.8, 26.5, 0.5, 0.2], "relative_variance": [0.49, 0.54, 0.97, 0.75]},
         {"mean": [25.2, 25.6, 0.6, 0.4], "relative_variance": [0.21, 0.21, 0.88, 1.38]}),
    26: ({"mean": [12.8, 12.7, 0.0, 0.0], "relative_variance": [0.62, 0.63, 0.1, 0.1]},
         {"mean": [13.3, 14.6, 0.0, 0.0], "relative_variance": [0.36, 0.23, 0.00, 0.00]}),
    16: ({"mean": [8.2, 7.7, 0.0, 0.0], "relative_variance": [0.61, 0.69, 0.0, 0.0]},
         {"mean": [7.5, 8.3, 0.1, 0.0], "relative_variance": [0.53, 0.47, 1.56, 0.00]}),
}

for _n, (_zero, _beta) in _T1.items():
    SCENARIOS += (
        Scenario(f"table1_n{_n}_zero", f"Table 1, N={_n}, beta=0", f"paper_table1_n{_n}.yaml", "zero",
                 "stationary", _zero, "160 samples of one run, t > 2 s", T1_REASONS),
        Scenario(f"table1_n{_n}_paper", f"Table 1, N={_n}, paper's beta", f"paper_table1_n{_n}.yaml",
                 "mission", "stationary", _beta, "160 samples of one run, t > 2 s", T1_REASONS),
        Scenario(f"table1_n{_n}_designed", f"Table 1, N={_n}, designed beta", f"paper_table1_n{_n}_auto.yaml",
                 "designed", "stationary", {}, "", T1_REASONS[:1]),
    )

SCENARIOS += (
    Scenario("tank_nobeta", "Tank, N=4, beta=0: switches in 240 s", "tank_experiment_nobeta.yaml", "mission",
             "switches", {"five_trial_mean": 25.4, "single_trial": 28},
             "five real trials (mean) and the single trial drawn in the experiment figure (a)", TANK_REASONS),
    Scenario("tank_beta", "Tank, N=4, beta=0.005: switches in 240 s", "tank_experiment.yaml", "mission",
             "switches", {"five_trial_mean": 15.6, "single_trial": 13},
             "five real trials (mean) and the single trial drawn in the experiment figure (b)", TANK_REASONS),
    Scenario("tank_designed", "Tank, N=4, designed beta: switches in 240 s", "tank_experiment.yaml", "designed",
             "switches", {}, "", ()),
)
