"""The floors stay in order: the drivers never import the ground station or the HIL."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_packages(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_drivers_import_neither_the_ground_station_nor_the_hil():
    bad = []
    for path in sorted((ROOT / "drivers").rglob("*.py")):
        for pkg in imported_packages(path):
            if pkg in ("ground_station", "hil_tests"):
                bad.append(f"{path.relative_to(ROOT)} imports {pkg}")
    assert not bad, "\n".join(bad)


def test_the_daemon_does_not_know_the_hil():
    bad = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "ground_station" / "daemon").rglob("*.py"))
           if "hil_tests" in set(imported_packages(p))]
    assert not bad, bad
