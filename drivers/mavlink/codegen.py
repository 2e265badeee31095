"""Generate code from the one Flotilla dialect (``flotilla.xml``) with mavgen.

Nothing generated is committed. The Python bindings are generated on first
use into a cache directory keyed by a hash of every XML file involved
(``flotilla.xml`` and the pymavlink ``common.xml`` it includes, with its own
includes) and the pymavlink version, under a file lock so that concurrent
first imports generate once.

Cache location: ``$FLOTILLA_CACHE_DIR/mavlink`` if set, else
``$XDG_CACHE_HOME/flotilla/mavlink``, else ``~/.cache/flotilla/mavlink``.

Command line (used by the firmware and onboard builds)::

    python -m drivers.mavlink.codegen --lang C --out firmware/build/mavlink
    python -m drivers.mavlink.codegen --lang onboard-table --out onboard/mavlink_table.py
    python -m drivers.mavlink.codegen --lang Python3 --out /tmp/flotilla_py

``C`` writes mavgen's C headers (``OUT/flotilla/mavlink.h`` is the one to
include, protocol headers in ``OUT``). ``onboard-table`` writes a small
MicroPython-compatible constants module (see :mod:`drivers.mavlink.onboard_table`).
"""

import argparse
import fcntl
import hashlib
import importlib.util
import os
import py_compile
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
DIALECT_XML = HERE / "flotilla.xml"  # same as drivers.mavlink.DIALECT_XML
DIALECT_NAME = "flotilla"
WIRE_PROTOCOL = "2.0"

_INCLUDE_RE = re.compile(rb"<include>\s*([^<\s]+)\s*</include>")


class CodegenError(RuntimeError):
    """mavgen failed or the dialect's XML files could not be found."""


def pymavlink_version():
    from importlib.metadata import version

    return version("pymavlink")


def pymavlink_dialect_dir():
    """Directory holding pymavlink's MAVLink 2 XML (common.xml etc.)."""
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def dialect_sources(xml_path=None):
    """All XML files the dialect needs, as ``[(name, bytes), ...]``.

    The dialect file comes first; each include is looked up next to the file
    that includes it, then in pymavlink's ``dialects/v20``.
    """
    xml_path = Path(xml_path or DIALECT_XML)
    std_dir = pymavlink_dialect_dir()
    seen = {}
    queue = [(xml_path.name, xml_path)]
    while queue:
        name, path = queue.pop(0)
        if name in seen:
            continue
        if not path.is_file():
            raise CodegenError(f"{name}: MAVLink XML not found (looked for {path})")
        data = path.read_bytes()
        seen[name] = data
        for inc in _INCLUDE_RE.findall(data):
            inc_name = inc.decode()
            local = path.parent / inc_name
            queue.append((Path(inc_name).name, local if local.is_file() else std_dir / inc_name))
    return list(seen.items())


def cache_key(xml_path=None):
    """Hex digest of the XML files, pymavlink's version and the wire protocol."""
    h = hashlib.sha256()
    h.update(f"pymavlink={pymavlink_version()};wire={WIRE_PROTOCOL};".encode())
    for name, data in dialect_sources(xml_path):
        h.update(name.encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
    return h.hexdigest()


def cache_root():
    base = os.environ.get("FLOTILLA_CACHE_DIR")
    if base:
        return Path(base) / "mavlink"
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg) if xdg else Path.home() / ".cache"
    return root / "flotilla" / "mavlink"


def _stage_sources(xml_path, build_dir):
    """Copy the dialect and every include into one folder; return the dialect copy."""
    sources = dialect_sources(xml_path)
    for name, data in sources:
        (build_dir / name).write_bytes(data)
    return build_dir / sources[0][0]


def run_mavgen(lang, out, xml_path=None):
    """Run ``python -m pymavlink.tools.mavgen`` for ``lang`` into ``out``.

    ``out`` is the output file (Python) or folder (C). Raises CodegenError
    with mavgen's last output line when it fails.
    """
    with tempfile.TemporaryDirectory(prefix="flotilla-mavgen-") as tmp:
        staged = _stage_sources(xml_path, Path(tmp))
        cmd = [sys.executable, "-m", "pymavlink.tools.mavgen", f"--lang={lang}",
               f"--wire-protocol={WIRE_PROTOCOL}", f"--output={out}", str(staged)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip() or proc.stdout.strip()).splitlines()[-1:] or ["no output"]
            raise CodegenError(f"mavgen --lang={lang} failed: {tail[0]}")


def generated_python_path(xml_path=None):
    """Path of the cached Python bindings; generates them when missing."""
    key = cache_key(xml_path)
    folder = cache_root() / key[:32]
    target = folder / f"{DIALECT_NAME}.py"
    if target.is_file():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not target.is_file():  # another process may have made it meanwhile
                tmp_out = folder / f".{DIALECT_NAME}.{os.getpid()}.py"
                run_mavgen("Python3", tmp_out, xml_path)
                os.replace(tmp_out, target)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return target


_loaded = {}


def load_dialect(xml_path=None):
    """Import (generating first if needed) the bindings of a dialect XML."""
    path = generated_python_path(xml_path)
    key = str(path)
    if key not in _loaded:
        # the bindings are 1.8 MB of Python: compiling them takes 0.3 s, so their
        # bytecode is cached beside them even where PYTHONDONTWRITEBYTECODE is set
        # (the import checks it against the source's mtime and size, as for any .pyc)
        pyc = importlib.util.cache_from_source(key)
        if not os.path.isfile(pyc):
            try:
                py_compile.compile(key, cfile=pyc, doraise=True)
            except OSError:
                pass            # a cache that cannot be written: the import compiles, slower
        mod_name = f"_flotilla_mavlink_{path.parent.name}"
        spec = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)
        _loaded[key] = module
    return _loaded[key]


def generate_c(out_dir, xml_path=None):
    """Write mavgen's C headers for the dialect into ``out_dir``; returns it."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_mavgen("C", out_dir, xml_path)
    return out_dir


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m drivers.mavlink.codegen",
        description="Generate code from drivers/mavlink/flotilla.xml with pymavlink's mavgen.",
    )
    parser.add_argument("--lang", required=True, choices=["C", "Python3", "onboard-table"],
                        help="C headers (folder), Python3 bindings (file) or the onboard constants table (file)")
    parser.add_argument("--out", required=True, help="output folder (C) or file (Python3, onboard-table)")
    args = parser.parse_args(argv)
    try:
        if args.lang == "C":
            generate_c(args.out)
        elif args.lang == "Python3":
            out = Path(args.out)
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(generated_python_path(), out)
        else:
            from .onboard_table import write_onboard_table

            write_onboard_table(args.out)
    except (CodegenError, OSError) as err:
        print(f"codegen: {err}", file=sys.stderr)
        return 1
    print(f"codegen: wrote {args.lang} to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
