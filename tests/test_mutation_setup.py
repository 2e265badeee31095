"""`make mutants-ground` itself, in a second: the configuration names files that exist and the
score script groups exactly them, mutmut's generator makes the allocator's mutants, and one
known mutant (the eligible share multiplied instead of divided) is killed by the fast tests.

The full run is `make mutants-ground` (docs/mutation.md); this keeps it from rotting.
"""

import importlib.util
import inspect
import textwrap
import tomllib
from pathlib import Path

import pytest

import ground_station.daemon.allocator as allocator_module
from ground_station.daemon.allocator import Allocator

ROOT = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def _score_groups():
    spec = importlib.util.spec_from_file_location("mutation_ground", ROOT / "mutation" / "ground.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.GROUPS


def test_configuration_names_real_files_and_the_score_groups_them_all():
    for path in CONFIG["only_mutate"] + CONFIG["pytest_add_cli_args_test_selection"]:
        assert (ROOT / path).is_file(), path
    grouped = [p for files in _score_groups().values() for p in files]
    assert sorted(grouped) == sorted(CONFIG["only_mutate"])
    assert all(any(p.startswith(s + "/") for s in CONFIG["source_paths"]) for p in grouped)


def test_a_known_allocator_mutant_is_made_and_killed(monkeypatch):
    from mutmut.mutation.file_mutation import create_mutations

    path = "ground_station/daemon/allocator.py"
    code = (ROOT / path).read_text()
    line = 1 + code.splitlines().index(
        "        self._rates[e] = r_ij * fleet.n_eligible(i, settled) / x_i if x_i else 0.0")
    module, mutations, _, _ = create_mutations(path, code, covered_lines={line})
    made = {(module.code_for_node(m.original_node), module.code_for_node(m.mutated_node)) for m in mutations}
    share = ("r_ij * fleet.n_eligible(i, settled) / x_i", "r_ij * fleet.n_eligible(i, settled) * x_i")
    assert share in made and len(made) >= 8
    source = textwrap.dedent(inspect.getsource(Allocator._edge)).replace(*share)
    namespace = dict(vars(allocator_module))
    exec(compile(source, "<mutant>", "exec"), namespace)

    import test_allocator_exact as fast
    from ground_station.mission.loader import load_mission

    tank = load_mission(fast.MISSIONS / "tank_experiment.yaml")
    fast.test_rates_scale_with_the_eligible_share_and_copy(tank)      # passes on the real code
    monkeypatch.setattr(Allocator, "_edge", namespace["_edge"])
    with pytest.raises(AssertionError):
        fast.test_rates_scale_with_the_eligible_share_and_copy(tank)
