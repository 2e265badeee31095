"""Shipped missions load; what the loader builds follows the schema's rules."""

import re
from pathlib import Path

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.mission.loader import load_mission
from ground_station.mission.sections import BUS_DEFAULTS, MOCAP_DEFAULTS, RADIO_DEFAULTS
from ground_station.model.gains import closed_class, stationary_mean

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
SHIPPED = sorted(MISSIONS.glob("*.yaml"))
REQUIRED_SHIPPED = {
    "paper_example1", "paper_example1_nobeta",
    "paper_table1_n16", "paper_table1_n26", "paper_table1_n52",
    "paper_table1_n16_auto", "paper_table1_n26_auto", "paper_table1_n52_auto",
    "tank_experiment", "tank_experiment_nobeta",
}
RING = [(0, 1), (0, 3), (1, 2), (2, 3)]  # t1-t2, t4-t1, t2-t3, t3-t4 as sorted index pairs


def ring(m):
    """The sorted index pairs of a ring t1-t2-...-tM-t1."""
    return sorted(tuple(sorted((i, (i + 1) % m))) for i in range(m))


def test_all_required_missions_are_shipped():
    assert REQUIRED_SHIPPED <= {p.stem for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_mission_loads_and_is_consistent(path):
    m = load_mission(path)
    assert m.name == path.stem
    n_tasks = m.n_tasks
    assert list(m.edges) == ring(n_tasks)          # every shipped mission is a ring
    assert ring(4) == RING
    assert m.initial.sum() == m.n_robots == m.target.sum()
    assert m.K.shape == (n_tasks, n_tasks)
    np.testing.assert_allclose(m.K.sum(axis=0), 0, atol=1e-12)
    held = set(closed_class(m.K))
    assert {i for i in range(n_tasks) if m.target[i] > 0} <= held
    assert np.max(np.abs(stationary_mean(m.K, m.n_robots) - m.target)) <= m.target_tolerance
    # inside the site (the paper's 4.5 m x 3.0 m tank unless the mission simulates a larger
    # one), every circle at least 0.5 m from the walls
    length, width = m.simulation["site_size_m"] or (4.5, 3.0)
    for t in m.tasks:
        x, y = t.position_m
        r = m.circle_radius_m
        assert 0.5 + r <= x <= length - 0.5 - r and 0.5 + r <= y <= width - 0.5 - r
    if m.beta is not None:
        assert np.array_equal(m.beta, m.beta.T)
        off = np.ones((n_tasks, n_tasks), dtype=bool)
        for i, j in m.edges:
            off[i, j] = off[j, i] = False
        assert np.all(m.beta[off] == 0) and np.all(m.beta >= 0)
    assert m.mocap.keys() == MOCAP_DEFAULTS.keys()
    assert m.radio.keys() == RADIO_DEFAULTS.keys()
    assert m.bus.keys() == BUS_DEFAULTS.keys()


def test_explicit_keys_mean_flow_from_src_to_dst():
    m = load_mission(MISSIONS / "paper_example1.yaml")
    names = m.task_names
    rates = m.raw["gains"]["explicit"]
    assert len(rates) == 8
    for key, k in rates.items():
        src, dst = (names.index(s) for s in key.split("->"))
        assert m.K[dst, src] == k
    np.testing.assert_allclose(np.diag(m.K), -(m.K.sum(axis=0) - np.diag(m.K)))
    # docs/model.md: the printed gains nearly balance the target
    np.testing.assert_allclose(m.K @ m.target, [0.9, 0.3, -0.9, -0.3], atol=1e-9)
    assert m.gain_source == "explicit" and m.gain_design is None


def test_per_task_beta_is_mean_of_endpoints_both_directions():
    m = load_mission(MISSIONS / "paper_example1.yaml")
    per_task = m.raw["beta"]["per_task"]
    b = [per_task[n] for n in m.task_names]
    assert m.beta_rule == "per-task (mean of endpoints)"
    for i, j in m.edges:
        assert m.beta[i, j] == m.beta[j, i] == pytest.approx((b[i] + b[j]) / 2)
    assert m.beta[0, 2] == m.beta[1, 3] == 0


def test_scalar_and_zero_beta():
    m = load_mission(MISSIONS / "tank_experiment.yaml")
    assert m.beta_rule == "scalar"
    for i, j in m.edges:
        assert m.beta[i, j] == m.beta[j, i] == m.raw["beta"]
    z = load_mission(MISSIONS / "tank_experiment_nobeta.yaml")
    assert np.all(z.beta == 0)
    np.testing.assert_array_equal(z.K, m.K)


def test_beta_auto_is_none():
    m = load_mission(MISSIONS / "paper_table1_n26_auto.yaml")
    assert m.beta is None and m.beta_auto and m.beta_rule == "auto"


def test_per_edge_beta_missing_edges_zero(tmp_path):
    text = (MISSIONS / "tank_experiment.yaml").read_text()
    text = text.replace("beta: 0.005", 'beta: {per_edge: {"t2-t1": 0.1, "t3-t4": 0.02}}')
    path = tmp_path / "m.yaml"
    path.write_text(text)
    m = load_mission(path)
    assert m.beta_rule == "per-edge"
    assert m.beta[0, 1] == m.beta[1, 0] == 0.1
    assert m.beta[2, 3] == m.beta[3, 2] == 0.02
    assert m.beta[1, 2] == m.beta[0, 3] == 0


def test_table1_fractions_round_by_largest_remainder():
    m26 = load_mission(MISSIONS / "paper_table1_n26.yaml")
    assert m26.initial.tolist() == [7, 6, 0, 13]   # quotas 6.5, 6.5, 0, 13: the tie goes to t1
    assert m26.target.tolist() == [13, 13, 0, 0]
    m16 = load_mission(MISSIONS / "paper_table1_n16.yaml")
    assert m16.initial.tolist() == [4, 4, 0, 8]
    assert m16.gain_source == "designed"
    assert np.all(np.diag(m16.K) <= -1.5 + 1e-9)


def test_tank_experiment_team():
    m = load_mission(MISSIONS / "tank_experiment.yaml")
    assert m.n_robots == len(m.boats) == 4
    assert [b.system_id for b in m.boats] == [1, 2, 3, 4]
    assert [b.rigid_body_id for b in m.boats] == [1, 2, 3, 4]
    for b, raw in zip(m.boats, m.raw["team"]["boats"]):
        assert b.xbee_address == int(raw["xbee_address"], 16)
    assert m.duration_s == 240 and m.circle_radius_m == 0.25
    assert m.initial.tolist() == [4, 0, 0, 0] and m.target.tolist() == [1, 1, 1, 1]
    off = ~np.eye(4, dtype=bool)
    adjacent = m.K[off] > 0
    assert np.all(m.K[off][adjacent] == 0.01) and adjacent.sum() == 8


def test_optional_sections_get_defaults(tmp_path):
    text = (MISSIONS / "tank_experiment.yaml").read_text()
    text = text[: text.index("mocap:")] + "radio: {baud: 115200}\n"
    path = tmp_path / "m.yaml"
    path.write_text(text)
    m = load_mission(path)
    assert m.mocap == MOCAP_DEFAULTS and m.bus == BUS_DEFAULTS
    assert m.radio == {**RADIO_DEFAULTS, "baud": 115200}


def test_team_given_as_mapping_counts(tmp_path):
    text = (MISSIONS / "paper_example1.yaml").read_text()
    text = text.replace("initial: [5, 15, 5, 5]", "initial: {t2: 15, t1: 5, t3: 5, t4: 5}")
    path = tmp_path / "m.yaml"
    path.write_text(text)
    assert load_mission(path).initial.tolist() == [5, 15, 5, 5]


def test_check_prints_summary_for_every_shipped_mission(capsys):
    assert main(["check", *map(str, SHIPPED)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    for path in SHIPPED:
        m = load_mission(path)
        block = out.split(f"{path}: ok: {m.name} (site {m.site})\n", 1)[1]
        assert re.search(r"tasks +4: t1 t2 t3 t4\n", block)
        assert f"team      N={m.n_robots}" in block
        assert f"initial   {m.initial.tolist()}" in block
        assert f"target    {m.target.tolist()}" in block
        assert f"beta      {m.beta_rule}" in block
        assert f"duration  {m.duration_s:g} s" in block
        assert ("designed (" if m.gain_source == "designed" else "explicit") in block
