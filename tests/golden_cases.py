"""Golden outcomes for decoder and codec tests: every case's exact result, pinned in a file.

A case is an input built by the test (a truncation, a byte set to a value, a field set to
an edge value) and its outcome is a short string: the exact one-line error, or what the
decoder returned. ``check(name, cases)`` compares them with ``tests/golden/NAME.json``;
``FLOTILLA_GOLDEN_WRITE=1 pytest ...`` rewrites the file (then read its diff: every changed
line is a changed behaviour). The file stores each distinct outcome once and, per case in
order, the index of its outcome, so a few thousand cases stay a few kilobytes.
"""

import json
import os
from pathlib import Path

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"


def check(name, cases):
    """``cases``: list of (description, outcome string), in a fixed order."""
    path = GOLDEN_DIR / f"{name}.json"
    outcomes, index = [], {}
    order = []
    for _, out in cases:
        if out not in index:
            index[out] = len(outcomes)
            outcomes.append(out)
        order.append(index[out])
    if os.environ.get("FLOTILLA_GOLDEN_WRITE"):
        rows = ",\n".join(json.dumps(o) for o in outcomes)
        nums = ",".join(map(str, order))
        path.write_text(f'{{"cases": {len(cases)},\n"outcomes": [\n{rows}],\n"order": [{nums}]}}\n')
    want = json.loads(path.read_text())
    assert want["cases"] == len(cases), f"{path.name}: {len(cases)} cases, the file has {want['cases']}"
    bad = []
    for k, (desc, out) in enumerate(cases):
        expect = want["outcomes"][want["order"][k]]
        if out != expect:
            bad.append(f"case {k} ({desc}):\n    want {expect}\n    got  {out}")
    assert not bad, f"{len(bad)} of {len(cases)} cases differ from {path.name}:\n" + "\n".join(bad[:5])
