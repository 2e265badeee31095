"""What a loaded, validated mission is. Produced only by ``mission.loader``.

Task indices are 0-based in code; names are what users see. Positions are
metres in the tank frame (x along the tank's long side, y to its left, z up;
yaw in radians, counter-clockwise from +x).
"""

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Task:
    name: str
    position_m: tuple  # (x, y) metres, tank frame


@dataclass(frozen=True)
class Boat:
    name: str
    system_id: int        # MAVLink system id, 1..254
    xbee_address: int     # 64-bit XBee address (SH << 32 | SL)
    rigid_body_id: int    # Motive rigid-body (streaming) id
    radio: int = 0        # index of the coordinator radio that carries it (Mission.radios)


@dataclass(frozen=True)
class GainDesignSpec:
    """The constraint set of paper eq. 9 as the mission states it."""

    min_outflow: float                       # 1/s; diag(K) <= -min_outflow
    max_rate: dict = field(default_factory=dict)  # {(src, dst): 1/s} upper bounds


@dataclass(frozen=True)
class Mission:
    source: str                 # path of the YAML file
    name: str
    site: str
    tasks: tuple                # of Task
    edges: tuple                # undirected edges as (i, j), i < j, sorted
    n_robots: int
    boats: tuple                # of Boat; empty when the team is given as N
    initial: np.ndarray         # int counts per task, sums to n_robots
    target: np.ndarray          # int counts per task (Xd), sums to n_robots
    K: np.ndarray               # gain matrix (1/s), explicit or designed
    gain_source: str            # "explicit" or "designed"
    gain_design: object         # design result (model.design) when designed, else None
    beta: object                # symmetric M x M array, 1/(s*robot), zero off the graph; None if auto
    beta_rule: str              # how beta was read: "scalar", "per-task (mean of endpoints)", "per-edge", "auto"
    circle_radius_m: float
    duration_s: float
    mocap: dict
    radio: dict
    bus: dict
    raw: dict = field(default_factory=dict, repr=False)  # the parsed YAML, for later sections
    target_tolerance: float = 1.0  # robots; K's stationary mean is within this of target per task
    simulation: dict = field(default_factory=dict)  # the HIL's settings (mission.simulation)
    daemon: dict = field(default_factory=dict)      # the daemon's settings (sections.DAEMON_DEFAULTS)
    switching: dict = field(default_factory=lambda: {"mode": "station", "counts_rate_hz": 2.0,
                                                     "setup_period_s": 2.0})  # mission.switching
    radios: tuple = ()          # one dict per coordinator radio (mission.radios); () = (radio,)

    @property
    def radio_list(self):
        """Every radio's settings, radio 0 first (the one ``radio`` when no list was given)."""
        return self.radios or (dict(self.radio, index=0),)

    @property
    def task_names(self):
        return [t.name for t in self.tasks]

    @property
    def n_tasks(self):
        return len(self.tasks)

    @property
    def beta_auto(self):
        return self.beta is None
