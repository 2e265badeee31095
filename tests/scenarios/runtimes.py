"""Runners: something that hosts one boat implementation and steps it.

Interface (what a firmware/simavr runner implements too)::

    runner.start(system_id, key=None, wrap_in_ms=None) -> dict
        boot the boat; ``wrap_in_ms``: start the boat's tick counter that many
        milliseconds before it wraps (None: wherever the implementation starts).
        Returns facts such as {"runtime": ..., "period": ticks period}.
    runner.step(dt_ms, rx) -> Observation
        deliver ``rx`` (bytes from the boat's XBee UART), advance the boat's
        clock by ``dt_ms`` and let it run; returns what it wrote and drives.
    runner.close()

``ProcessRunner`` runs onboard/host/driver.py in a child process (CPython,
unix MicroPython or WebAssembly MicroPython under node) over stdin/stdout
records (see that file).
"""

import json
import os
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ONBOARD = ROOT / "onboard"
HOST = ONBOARD / "host"
BUILD = ROOT / "build" / "onboard"
TOOLS = ROOT / ".tools"
MPY_UNIX = TOOLS / "mpy-venv" / "bin" / "micropython"
MPY_WASM_DIR = TOOLS / "mpy-wasm"
WASM_RUNNER = HOST / "wasm" / "run.mjs"
HEAPSIZE = os.environ.get("FLOTILLA_ONBOARD_HEAP", "512k")

RUNTIMES = ("cpython", "micropython-unix", "micropython-wasm")


class RunnerError(RuntimeError):
    pass


@dataclass
class Observation:
    tx: bytes            # bytes the boat wrote to its XBee UART during the step
    left: int            # thrust command, per mille (-1000..1000)
    right: int
    state: int | None = None      # FLOTILLA_BOAT_STATE when the runner can see it
    failsafe: int | None = None


_table_done = []


def ensure_table():
    """Generate build/onboard/mavlink_table.py from the dialect (atomic; once per process)."""
    target = BUILD / "mavlink_table.py"
    if _table_done:
        return target
    from drivers.mavlink.onboard_table import write_onboard_table

    BUILD.mkdir(parents=True, exist_ok=True)
    tmp = BUILD / f".mavlink_table.{os.getpid()}.py"
    write_onboard_table(tmp)
    if target.is_file() and target.read_bytes() == tmp.read_bytes():
        tmp.unlink()
    else:
        os.replace(tmp, target)
    _table_done.append(True)
    return target


def tool_missing(runtime):
    """None when the runtime can run, else a one-line reason."""
    if runtime == "micropython-unix" and not MPY_UNIX.exists():
        return f"{MPY_UNIX} missing: run `make onboard-tools`"
    if runtime == "micropython-wasm":
        pkg = MPY_WASM_DIR / "node_modules" / "@micropython" / "micropython-webassembly-pyscript"
        if not pkg.is_dir():
            return f"{pkg} missing: run `make onboard-tools`"
    return None


def command_for(runtime, script, heapsize=HEAPSIZE, paths=None):
    """(argv, env) running ``script`` on ``runtime`` with ``paths`` importable
    (default: the host layer, onboard/ and the generated table)."""
    paths = [str(p) for p in (paths or (HOST, ONBOARD, BUILD))]
    env = dict(os.environ)
    if runtime == "cpython":
        env["PYTHONPATH"] = os.pathsep.join(paths)
        return [sys.executable, "-S", str(script)], env
    if runtime == "micropython-unix":
        env["MICROPYPATH"] = os.pathsep.join(paths)
        return [str(MPY_UNIX), "-X", f"heapsize={heapsize}", str(script)], env
    if runtime == "micropython-wasm":
        cmd = ["node", str(WASM_RUNNER), str(MPY_WASM_DIR), "-X", f"heapsize={heapsize}"]
        for p in paths:
            cmd += ["--path", p]
        return cmd + [str(script)], env
    raise RunnerError(f"unknown runtime {runtime!r}; known: {', '.join(RUNTIMES)}")


def run_script(runtime, script, stdin=b"", timeout=60, heapsize="4m"):
    """Run a MicroPython-compatible script on a runtime; (returncode, stdout, stderr)."""
    reason = tool_missing(runtime)
    if reason:
        raise RunnerError(reason)
    cmd, env = command_for(runtime, script, heapsize)
    proc = subprocess.run(cmd, input=stdin, capture_output=True, env=env, timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


class Runner:
    """Documentation of the interface; see the module docstring."""

    def start(self, system_id, key=None, wrap_in_ms=None):
        raise NotImplementedError

    def step(self, dt_ms, rx):
        raise NotImplementedError

    def jump_ms(self, ms):
        """Advance the boat's tick counter by ms (< 2**29) without running it."""
        raise NotImplementedError

    def close(self):
        raise NotImplementedError


class ProcessRunner(Runner):
    def __init__(self, runtime, heapsize=HEAPSIZE, uart_any_one=False):
        reason = tool_missing(runtime)
        if reason:
            raise RunnerError(reason)
        ensure_table()
        self.runtime = runtime
        self.uart_any_one = uart_any_one
        cmd, env = command_for(runtime, HOST / "driver.py", heapsize)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, env=env, bufsize=0)
        self.info = None

    def _put(self, tag, payload):
        try:
            self.proc.stdin.write(tag + struct.pack("<H", len(payload)) + payload)
        except BrokenPipeError:
            self._died()

    def _read(self, n):
        buf = b""
        while len(buf) < n:
            chunk = self.proc.stdout.read(n - len(buf))
            if not chunk:
                self._died(buf)
            buf += chunk
        self._last = buf[-200:]
        return buf

    def _get(self):
        head = self._read(3)
        n = head[1] | head[2] << 8
        try:
            return head[:1], self._read(n) if n else b""
        except RunnerError as err:
            raise RunnerError(f"{err}\n(after {head!r})") from None

    def _died(self, seen=b""):
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        rest = getattr(self, "_last", b"") + seen + self.proc.stdout.read()
        err = self.proc.stderr.read().decode(errors="replace")
        # some ports print tracebacks on stdout: show what came instead of records
        raise RunnerError(f"{self.runtime} boat process died (exit {self.proc.returncode}):\n"
                          f"{err}{rest.decode(errors='replace')[-2000:]}")

    def start(self, system_id, key=None, wrap_in_ms=None):
        cfg = {"system_id": system_id, "key": key.hex() if key else None,
               "wrap_in_ms": wrap_in_ms, "uart_any_one": self.uart_any_one}
        self._put(b"I", json.dumps(cfg).encode())
        tag, payload = self._get()
        if tag != b"R":
            self._died(tag + payload)
        self.info = json.loads(payload)
        return self.info

    def step(self, dt_ms, rx):
        if rx:
            for i in range(0, len(rx), 0xFFFF):
                self._put(b"U", rx[i:i + 0xFFFF])
        self._put(b"T", struct.pack("<I", dt_ms))
        tx = b""
        while True:
            tag, payload = self._get()
            if tag == b"U":
                tx += payload
            elif tag == b"M":
                left, right, state, failsafe, _ticks = struct.unpack("<hhBBI", payload)
                return Observation(tx, left, right, state, failsafe)
            else:
                self._died(tag + payload)

    def jump_ms(self, ms):
        self._put(b"J", struct.pack("<I", ms))

    def close(self):
        if self.proc.poll() is None:
            try:
                self._put(b"Q", b"")
                self.proc.stdin.close()
            except (BrokenPipeError, RunnerError):
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()
