"""The deployed onboard code stays plain MicroPython, with hardware behind one module."""

import ast
from pathlib import Path

ONBOARD = Path(__file__).resolve().parents[1] / "onboard"
DEPLOYED = sorted((ONBOARD / "flotboat").glob("*.py")) + [ONBOARD / "main.py"]
FORBIDDEN = {"dataclasses", "typing", "enum", "threading", "asyncio", "abc", "functools",
             "__future__"}


def imports(path):
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add((node.module or "").split(".")[0])
    return tree, names


def test_no_cpython_only_features():
    assert len(DEPLOYED) >= 8
    for path in DEPLOYED:
        tree, names = imports(path)
        assert not names & FORBIDDEN, f"{path.name} imports {names & FORBIDDEN}"
        for node in ast.walk(tree):
            assert not isinstance(node, ast.Match), f"{path.name}:{node.lineno}: match statement"
            assert not isinstance(node, (ast.AnnAssign,)), f"{path.name}:{node.lineno}: annotation"
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert not node.returns and not any(a.annotation for a in node.args.args), \
                    f"{path.name}:{node.lineno}: type annotations"
                for dec in node.decorator_list:
                    assert "native" not in ast.unparse(dec) and "viper" not in ast.unparse(dec), \
                        f"{path.name}:{node.lineno}: native code emitters are not on every port"


def test_only_hw_machine_touches_hardware():
    for path in DEPLOYED:
        _, names = imports(path)
        if path.name == "hw_machine.py":
            assert "machine" in names
        else:
            assert "machine" not in names, f"{path.name} imports machine"


def test_constants_live_in_config():
    """Tunable numbers are micropython.const names in config.py, not literals elsewhere."""
    tree, _ = imports(ONBOARD / "flotboat" / "config.py")
    consts = [n for n in tree.body if isinstance(n, ast.Assign)]
    assert len(consts) >= 15
    for n in consts:
        assert isinstance(n.value, ast.Call) and ast.unparse(n.value.func) == "const", ast.unparse(n)
    boat = (ONBOARD / "flotboat" / "boat.py").read_text()
    for name in ("POSE_TIMEOUT_MS", "GCS_TIMEOUT_MS", "CONTROL_PERIOD_MS", "TELEMETRY_PERIOD_MS"):
        assert f"C.{name}" in boat


def test_no_shadowing_micropython_module():
    """No micropython.py anywhere a runtime could import it instead of the real module."""
    root = ONBOARD.parent
    for d in (root, ONBOARD, ONBOARD / "host", ONBOARD / "flotboat", root / "tests"):
        assert not (d / "micropython.py").exists(), d
