"""The boat's mutation testing (boat_mutants/, make mutants-boat) judges mutants right.

- generate: a mutant that changes only a comment or a docstring is no mutant,
  one that does not compile is stillborn, C++ comments do not count;
- judge: a real onboard mutant (disarm no longer latching the e-stop) is
  killed by the scenario harness under unix MicroPython, the unmutated copy
  of onboard/ survives the same scenario, and a mutant that does not load is
  stillborn, not killed.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from boat_mutants import generate

ROOT = Path(__file__).resolve().parents[1]

PY = '''"""Doc."""


def f(a, b):
    """Add."""
    # the sum
    return a + b
'''


def test_comment_and_docstring_mutants_are_not_mutants():
    base, ok = generate._code_of("onboard", PY)
    assert ok
    assert generate._code_of("onboard", PY.replace("# the sum", "# the difference"))[0] == base
    assert generate._code_of("onboard", PY.replace('"""Add."""', '"""Subtract."""'))[0] == base
    code, ok = generate._code_of("onboard", PY.replace("a + b", "a - b"))
    assert ok and code != base


def test_python_that_does_not_compile_is_stillborn():
    assert generate._code_of("onboard", PY.replace("a + b", "a +* b"))[1] is False
    # parses, but a `continue` outside a loop does not compile
    assert generate._code_of("onboard", PY.replace("    return", "    continue\n    return"))[1] is False


def test_cpp_comments_do_not_count():
    c = "int f(int a) { /* a+1 */ return a + 1; // a plus one\n}\n"
    base = generate._code_of("firmware", c)[0]
    assert generate._code_of("firmware", c.replace("/* a+1 */", "/* a-1 */"))[0] == base
    assert generate._code_of("firmware", c.replace("// a plus one", "// a minus one"))[0] == base
    assert generate._code_of("firmware", c.replace("a + 1;", "a - 1;"))[0] != base
    assert generate._code_of("firmware", 'char *s = "/* x */";')[0] != generate._code_of("firmware", 'char *s = "";')[0]


def test_first_change_names_the_line():
    line, before, after = generate._first_change(PY, PY.replace("a + b", "a - b"))
    assert (line, before.strip(), after.strip()) == (7, "return a + b", "return a - b")


def _judge(tmp_path, edit=None):
    copy = tmp_path / "onboard"
    shutil.copytree(ROOT / "onboard", copy, ignore=shutil.ignore_patterns("__pycache__"))
    boat = copy / "flotboat" / "boat.py"
    if edit:
        old, new = edit
        text = boat.read_text()
        assert old in text
        boat.write_text(text.replace(old, new, 1))
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("FLOTILLA_ONBOARD_DIR", None)
    # one scenario on the first runtime is enough to see the verdict
    proc = subprocess.run(
        [sys.executable, "-c",
         "import json, os, sys\n"
         "from boat_mutants import judge\n"
         f"os.environ['FLOTILLA_ONBOARD_DIR'] = {str(copy)!r}\n"
         "judge.ONBOARD_RUNTIMES = ('micropython-unix',)\n"
         "judge.UNIT_TESTS = {}\n"
         "try:\n"
         "    r = judge.judge_onboard('boat.py', ['disarm_latches'])\n"
         "except judge.Killed as k:\n"
         "    r = k.result\n"
         "print(json.dumps(r))\n"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_disarm_not_latching_is_killed_and_the_real_boat_survives(tmp_path):
    # the disarm branch of the e-stop: ARM_DISARM param1 0 must latch like terminate
    mutant = ("if cmd == D.MAV_CMD_DO_FLIGHTTERMINATION or cmd == D.MAV_CMD_COMPONENT_ARM_DISARM:",
              "if cmd == D.MAV_CMD_DO_FLIGHTTERMINATION:")
    r = _judge(tmp_path / "m", mutant)
    assert (r["status"], r["runtime"], r["by"]) == ("killed", "micropython-unix", "disarm_latches"), r
    r = _judge(tmp_path / "real")
    assert r["status"] == "survived", r


def test_a_mutant_that_does_not_load_is_stillborn(tmp_path):
    r = _judge(tmp_path, ("class Boat:", "class Boat:\n    continue"))
    assert r["status"] == "stillborn", r
