"""Score of `make mutants-ground`: mutmut's results per target group, survivors with their line.

Run after ``mutmut run`` from the project root::

    python mutation/ground.py            # table per group, every survivor; exit 1 below --min
    python mutation/ground.py --min 0.9  # the threshold (default 0.9, per group)

mutmut keeps one verdict per mutant in ``mutants/<file>.meta`` (exit codes of the
test run: 1 or 3 killed, 0 survived, 33 no test reached the function, 24/36/152
timeout). A timeout counts as killed (the mutant made the tests spin), a mutant
no selected test reaches counts as survived, and a mutant never run is an error:
the score is only given for a complete run.

Each survivor is printed as ``file:line`` of the original source, the line before
and after the mutation, so docs/mutation.md can say why it is harmless.
"""

import argparse
import ast
import json
import sys
from pathlib import Path

GROUPS = {
    "allocator": ["ground_station/daemon/allocator.py", "ground_station/model/rates.py"],
    "natnet": ["drivers/natnet/wire.py", "drivers/natnet/messages.py",
               "drivers/natnet/frame.py", "drivers/natnet/modeldef.py"],
    "xbee": ["drivers/xbee/frames.py", "drivers/xbee/decoder.py"],
    "mavlink": ["drivers/mavlink/link.py"],
    "bus": ["drivers/bus/messages.py"],
}
KILLED = {1, 3, 24, -24, 36, 152, 255}
SURVIVED = {0, 5, 33}


def _functions(tree):
    """name -> FunctionDef, for module functions and methods (mutmut's mangled names)."""
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    out[sub.name] = sub
                    out[f"{node.name}.{sub.name}"] = sub
    return out


def _original_def(src_funcs, mangled):
    """The original function of mutmut's ``x_name`` or ``xǁClassǁname``."""
    if mangled.startswith("xǁ"):
        _, cls, name = mangled.split("ǁ")
        return src_funcs.get(f"{cls}.{name}")
    return src_funcs.get(mangled[2:])


def _body_lines(text, node):
    """The function's lines, its name taken out of the def line (the mutant's name differs)."""
    lines = text.splitlines()[node.lineno - 1:node.end_lineno]
    return [lines[0].replace(node.name, "NAME", 1)] + lines[1:]


def survivors_of(path, keys, mutants_dir):
    """(line, before, after) of each surviving mutant key of ``path``."""
    mtext = (mutants_dir / path).read_text()
    mfuncs = _functions(ast.parse(mtext))
    stext = Path(path).read_text()
    sfuncs = _functions(ast.parse(stext))
    out = []
    for key in keys:
        fname = key.rsplit(".", 1)[-1]                      # x_name__mutmut_7 / xǁCǁm__mutmut_7
        mangled, _, _ = fname.rpartition("__mutmut_")
        orig, mut = mfuncs.get(f"{mangled}__mutmut_orig"), mfuncs.get(fname)
        src = _original_def(sfuncs, mangled)
        if orig is None or mut is None or src is None:
            out.append((key, 0, "?", "?"))
            continue
        a, b = _body_lines(mtext, orig), _body_lines(mtext, mut)
        idx = next((n for n, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        before = a[idx].strip() if idx < len(a) else ""
        after = b[idx].strip() if idx < len(b) else "(line removed)"
        out.append((key, src.lineno + idx, before.replace("NAME", src.name), after.replace("NAME", src.name)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--min", type=float, default=0.9, help="kill rate each group must reach (default 0.9)")
    ap.add_argument("--mutants-dir", default="mutants", help="mutmut's working copy (default mutants)")
    ap.add_argument("--partial", action="store_true", help="score what has run so far (a run under way)")
    args = ap.parse_args(argv)
    mdir = Path(args.mutants_dir)
    failed = False
    rows = []
    listing = []
    for group, files in GROUPS.items():
        tot = kil = 0
        for path in files:
            meta = mdir / (path + ".meta")
            if not meta.is_file():
                print(f"mutation: {meta}: missing (run mutmut first)", file=sys.stderr)
                return 2
            try:
                codes = json.loads(meta.read_text())["exit_code_by_key"]
            except ValueError:
                if not args.partial:
                    raise
                continue          # being written by the run under way
            pending = [k for k, c in codes.items() if c is None]
            if pending and not args.partial:
                print(f"mutation: {path}: {len(pending)} mutants not run (e.g. {pending[0]})", file=sys.stderr)
                return 2
            codes = {k: c for k, c in codes.items() if c is not None}
            surv = sorted((k for k, c in codes.items() if c not in KILLED),
                          key=lambda k: (k.rsplit("__mutmut_", 1)[0], int(k.rsplit("_", 1)[1])))
            tot += len(codes)
            kil += len(codes) - len(surv)
            for key, line, before, after in survivors_of(path, surv, mdir):
                listing.append(f"{path}:{line}  {before}  ->  {after}  [{key} exit {codes[key]}]")
        score = kil / tot if tot else 1.0
        rows.append((group, tot, kil, tot - kil, score))
        failed |= score < args.min
    print("survivors:")
    print("\n".join(listing) if listing else "  none")
    print()
    print(f"{'group':10} {'mutants':>8} {'killed':>8} {'survived':>9} {'score':>7}")
    for group, tot, kil, sur, score in rows:
        print(f"{group:10} {tot:8d} {kil:8d} {sur:9d} {score:7.1%}")
    t = sum(r[1] for r in rows)
    k = sum(r[2] for r in rows)
    print(f"{'all':10} {t:8d} {k:8d} {t - k:9d} {k / t:7.1%}")
    if failed:
        print(f"mutation: a group kills fewer than {args.min:.0%} of its mutants", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
