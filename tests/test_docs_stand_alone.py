"""The project stands alone: a clone has no shared folder beside it, so nothing may point there.

The model's exact reading lives in ``docs/model.md`` (linked from the README), and
the paper is cited by its arXiv number.
"""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# written in two halves so that this file does not match itself
OUTSIDE = ("../" + "shared", "MODEL" + ".md")


def tracked_text_files():
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True)
    for name in out.stdout.splitlines():
        p = ROOT / name
        if p.suffix in {".py", ".md", ".yaml", ".yml", ".toml", ".mk", ".txt", ".cpp", ".h", ".ino"} \
                or p.name in {"Makefile", "run"}:
            yield p


def test_no_tracked_file_points_outside_the_clone():
    hits = []
    for p in tracked_text_files():
        text = p.read_text(errors="replace")
        for needle in OUTSIDE:
            if needle in text:
                hits.append(f"{p.relative_to(ROOT)}: {needle}")
    assert hits == []


def test_readme_links_the_model_page_and_cites_the_paper():
    readme = (ROOT / "README.md").read_text()
    assert "(docs/model.md)" in readme
    assert "arXiv:2212.09816" in readme
    model = (ROOT / "docs" / "model.md").read_text()
    # the three readings a newcomer needs: the source index, the per-edge beta, the reversal
    assert "from task j into\ntask i" in model or "from task j into task i" in model
    assert "mean of the two\nendpoints" in model or "mean of the two endpoints" in model
    assert "max(a_ij, 0) + max(-a_ji, 0)" in model
