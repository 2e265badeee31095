"""The generated code a HIL process needs is made once, not in every process: the
boats' MAVLink table (build/onboard/mavlink_table.py, kept while its key holds) and the
bytecode of the dialect's Python bindings (kept beside them, PYTHONDONTWRITEBYTECODE
or not)."""

import os
import struct
import subprocess
import sys
from importlib.util import cache_from_source

from drivers.mavlink import codegen
from drivers.mavlink.onboard_table import build_table, render_table
from hil_tests.agents import base


def fresh(monkeypatch, tmp_path):
    monkeypatch.setattr(base, "BUILD", tmp_path)
    monkeypatch.setattr(base, "_table_done", [])


def test_the_table_is_built_once_and_again_when_its_sources_change(monkeypatch, tmp_path):
    fresh(monkeypatch, tmp_path)
    path = base.ensure_table()
    first, rest = path.read_text().split("\n", 1)
    assert first == f"# table key {base.table_key()}" and rest == render_table(build_table())
    built = []
    monkeypatch.setattr("drivers.mavlink.onboard_table.build_table",
                        lambda: built.append(1) or {"MSG_ID_X": 1})
    base._table_done.clear()
    assert base.ensure_table().read_text() == first + "\n" + rest and not built     # kept
    base._table_done.clear()
    monkeypatch.setattr(base, "table_key", lambda: "another")
    assert base.ensure_table().read_text() == "# table key another\n" + render_table({"MSG_ID_X": 1})
    assert built == [1]


def test_the_key_covers_the_generator_and_the_dialect(monkeypatch, tmp_path):
    key = base.table_key()
    real = codegen.HERE
    fake = tmp_path / "mavlink"
    fake.mkdir()
    for src in real.glob("*.py"):
        (fake / src.name).write_bytes(src.read_bytes())
    monkeypatch.setattr(codegen, "HERE", fake)
    assert base.table_key() == key
    (fake / "messages.py").write_bytes((real / "messages.py").read_bytes() + b"\nPOSE_SLOTS = 7\n")
    assert base.table_key() != key
    monkeypatch.setattr(codegen, "HERE", real)
    monkeypatch.setattr(codegen, "cache_key", lambda xml_path=None: "other xml")
    assert base.table_key() != key


def test_the_bindings_bytecode_is_kept_beside_them(tmp_path):
    """A process that loads the dialect leaves a .pyc the next one's import accepts
    (source mtime and size in its header), with PYTHONDONTWRITEBYTECODE set."""
    src = codegen.generated_python_path()
    cache = tmp_path / "mavlink" / src.parent.name
    cache.mkdir(parents=True)
    copy = cache / src.name
    copy.write_bytes(src.read_bytes())
    env = dict(os.environ, FLOTILLA_CACHE_DIR=str(tmp_path), PYTHONDONTWRITEBYTECODE="1")
    run = [sys.executable, "-c", "from drivers.mavlink import dialect; "
           "print(dialect().MAVLINK_MSG_ID_FLOTILLA_POSE_RELAY)"]
    pyc = cache_from_source(str(copy))
    assert not os.path.exists(pyc)
    out = subprocess.run(run, env=env, capture_output=True, text=True, check=True).stdout
    with open(pyc, "rb") as fh:
        head = fh.read(16)
    st = copy.stat()
    assert struct.unpack("<4xIII", head) == (0, int(st.st_mtime) & 0xFFFFFFFF, st.st_size & 0xFFFFFFFF)
    # a cache that cannot be written (here: a file where __pycache__ would go) costs
    # time, not the load
    os.unlink(pyc)
    os.rmdir(copy.parent / "__pycache__")
    (copy.parent / "__pycache__").write_text("")
    again = subprocess.run(run, env=env, capture_output=True, text=True)
    assert again.returncode == 0 and again.stdout == out, again.stderr
