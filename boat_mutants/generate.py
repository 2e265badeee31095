"""The boat logic's mutants: universalmutator's regular-expression mutants of each file.

universalmutator (PyPI) writes every mutant of a source file as a whole file;
this module runs it once per source (cached under build/mutants_boat/gen/ by
the source's hash), drops the mutants that change no code (a comment or a
docstring; for Python the syntax tree without docstrings is compared, for C++
the token stream without comments), marks the Python ones that do not parse
as stillborn, and names each mutant by its first changed line.

Why universalmutator and not mutmut for this half: mutmut mutates Python and
runs its tests in the same CPython, but the boat code must run under the real
MicroPython ports and the firmware under avr-gcc and simavr; universalmutator
only writes mutant files (Python and C++ rules alike), and the runner
(boat_mutants.judge) plays the scenarios on them.
"""

import ast
import hashlib
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "build" / "mutants_boat" / "gen"

# The boat logic: what decides what the boat does (guidance and the circle,
# the state machine and failsafes, the e-stop latch, command handling,
# signing checks, the codecs).  Board glue (hw_machine, motors, identity,
# main.py), the constants (config) and onboard switching (its own
# cross-check tests, not the scenarios) are left out.
ONBOARD_FILES = ("boat.py", "guidance.py", "mavlink.py", "xbee.py", "latch.py")
FIRMWARE_FILES = ("boat.cpp", "guidance.cpp", "mav.cpp", "xbee.cpp")


def source_path(kind, name):
    return ROOT / ("onboard/flotboat" if kind == "onboard" else "firmware/flotboat") / name


class Mutant:
    """One mutant: ``key`` "kind/file#n"; ``text`` the whole mutated file."""

    def __init__(self, kind, name, index, text, line, before, after):
        self.kind, self.name, self.index, self.text = kind, name, index, text
        self.line, self.before, self.after = line, before, after
        self.stillborn = False
        self.digest = hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def key(self):
        return f"{self.kind}/{self.name}#{self.index}"

    def describe(self):
        return f"{self.name}:{self.line}: {self.before.strip()}  ==>  {self.after.strip()}"


def _strip_docstrings(tree):
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


_C_TOKENS = re.compile(r'"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'|//[^\n]*|/\*.*?\*/|\S', re.S)


def _c_code(text):
    """C++ tokens (characters outside strings) without comments or whitespace."""
    return "".join(t for t in _C_TOKENS.findall(text) if not t.startswith(("//", "/*")))


def _code_of(kind, text):
    """(comparable form of the code, parses): comments and docstrings do not count."""
    if kind == "onboard":
        try:
            tree = ast.parse(text)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                compile(tree, "mutant.py", "exec")     # e.g. a `continue` outside a loop
            code = _strip_docstrings(tree)
        except SyntaxError:
            return None, False
    else:
        code = _c_code(text)
    return hashlib.sha256(code.encode()).digest(), True


def _first_change(orig, text):
    """(first changed line, 1-based; the original lines; the mutant's lines)."""
    a, b = orig.splitlines(), text.splitlines()
    i = 0
    while i < len(a) and i < len(b) and a[i] == b[i]:
        i += 1
    j = 0
    while j < len(a) - i and j < len(b) - i and a[-1 - j] == b[-1 - j]:
        j += 1
    before = "\n".join(a[i:len(a) - j]) or "(nothing)"
    after = "\n".join(b[i:len(b) - j]) or "(line deleted)"
    return i + 1, before, after


def _generate(src, out):
    """Run universalmutator's `mutate` on src into out (once per source hash)."""
    digest = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
    done = out / f".done-{digest}"
    if done.exists():
        return
    if out.exists():
        for p in out.iterdir():
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    mutate = Path(sys.executable).with_name("mutate")
    lang = "python" if src.suffix == ".py" else "cpp"
    proc = subprocess.run([str(mutate), str(src), lang, "--noCheck", "--mutantDir", str(out)],
                          capture_output=True, text=True, cwd=out)
    if proc.returncode != 0:
        raise RuntimeError(f"universalmutator failed on {src}: {proc.stderr.strip()[-300:]}")
    done.touch()


def mutants_of(kind, name):
    """Every mutant of one file that changes its code, in universalmutator's order
    (the filtered list is cached beside the mutants: the syntax trees take a minute)."""
    src = source_path(kind, name)
    out = GEN / kind / name
    _generate(src, out)
    stem, ext = src.stem, src.suffix
    digest = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
    index = out / f".index-{digest}.json"
    if index.exists():
        rows = json.loads(index.read_text())
    else:
        rows = _filter(kind, src, out)
        index.write_text(json.dumps(rows))
    result = []
    for i, stillborn, line, before, after in rows:
        m = Mutant(kind, name, i, (out / f"{stem}.mutant.{i}{ext}").read_text(), line, before, after)
        m.stillborn = stillborn
        result.append(m)
    return result


def _filter(kind, src, out):
    orig = src.read_text()
    base, _ = _code_of(kind, orig)
    stem, ext = src.stem, src.suffix
    files = sorted(out.glob(f"{stem}.mutant.*{ext}"), key=lambda p: int(p.name.split(".")[-2]))
    rows, seen = [], set()
    for p in files:
        text = p.read_text()
        code, parses = _code_of(kind, text)
        if parses and (code == base or code in seen):
            continue      # changes only a comment or a docstring, or repeats another mutant
        if parses:
            seen.add(code)
        line, before, after = _first_change(orig, text)
        rows.append([int(p.name.split(".")[-2]), not parses, line, before, after])
    return rows
