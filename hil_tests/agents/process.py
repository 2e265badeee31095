"""Agents in a child process: onboard/host/driver.py on CPython, unix MicroPython
(64-bit) or WebAssembly MicroPython under node (32-bit, like the boards).

The parent and the driver exchange binary records over the child's stdin and
stdout (format in onboard/host/driver.py).  One step is one write each way:
an ``S`` record (clock advance + UART bytes) in, ``U`` (bytes out, when any)
+ ``M`` (motors, pulses, state) back.  ``send_step`` writes without waiting,
``finish_step`` reads, so ``step_many`` keeps every child busy at once.
"""

import json
import os
import struct
import subprocess
import sys

from .base import BUILD, HOST, ONBOARD, ROOT, Agent, AgentError, Observation, check_step_args
from .base import ensure_table

TOOLS = ROOT / ".tools"
MPY_UNIX = TOOLS / "mpy-venv" / "bin" / "micropython"
MPY_WASM_DIR = TOOLS / "mpy-wasm"
WASM_RUNNER = HOST / "wasm" / "run.mjs"
HEAPSIZE = os.environ.get("FLOTILLA_ONBOARD_HEAP", "512k")

RUNTIMES = ("cpython", "micropython-unix", "micropython-wasm")
KIND_RUNTIME = {"cpython": "cpython", "micropython": "micropython-unix", "wasm": "micropython-wasm"}
# what sys.maxsize must say on each kind (the WebAssembly port is the 32-bit one)
EXPECT_BITS = {"micropython-wasm": 32}
_M = struct.Struct("<hhBBIii")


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
    raise AgentError(f"unknown runtime {runtime!r}; known: {', '.join(RUNTIMES)}")


def run_script(runtime, script, stdin=b"", timeout=60, heapsize="4m"):
    """Run a MicroPython-compatible script on a runtime; (returncode, stdout, stderr)."""
    reason = tool_missing(runtime)
    if reason:
        raise AgentError(reason)
    cmd, env = command_for(runtime, script, heapsize)
    proc = subprocess.run(cmd, input=stdin, capture_output=True, env=env, timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


def _pulse_us(ns):
    return float("nan") if ns < 0 else ns / 1000.0


class ProcessAgent(Agent):
    """The boat code in a child process.

    ``runtime``: "cpython", "micropython-unix" or "micropython-wasm" (or the
    agent kinds "micropython", "wasm").  Options: ``heapsize`` (MicroPython
    heap, e.g. "512k"), ``uart_any_one``, ``wrap_in_ms``, ``start_ticks``.
    Also the old runner interface (``start(system_id, key, wrap_in_ms)``) of
    tests/scenarios/runtimes.py, which re-exports this class as ProcessRunner.
    """

    def __init__(self, runtime, system_id=3, key=None, heapsize=HEAPSIZE, uart_any_one=False,
                 wrap_in_ms=None, start_ticks=None):
        runtime = KIND_RUNTIME.get(runtime, runtime)
        if runtime not in RUNTIMES:
            raise AgentError(f"unknown runtime {runtime!r}; known: {', '.join(RUNTIMES)}")
        reason = tool_missing(runtime)
        if reason:
            raise AgentError(reason)
        if key is not None and len(key) != 32:
            raise AgentError(f"{runtime} agent: key has {len(key)} bytes, a MAVLink signing key has 32")
        ensure_table()
        self.runtime = runtime
        self.kind = {v: k for k, v in KIND_RUNTIME.items()}[runtime]
        self.system_id, self.key = system_id, key
        self.wrap_in_ms, self.start_ticks = wrap_in_ms, start_ticks
        self.uart_any_one = uart_any_one
        cmd, env = command_for(runtime, HOST / "driver.py", heapsize)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, env=env, bufsize=0)
        self._in = self.proc.stdin
        self._out = open(self.proc.stdout.fileno(), "rb", buffering=1 << 16, closefd=False)
        self.info = None
        self._last = b""

    # --- records ----------------------------------------------------------------
    def _write(self, data):
        try:
            self._in.write(data)
        except (BrokenPipeError, OSError):
            self._died()

    def _read(self, n):
        buf = self._out.read(n)
        if buf is None or len(buf) < n:
            self._died(buf or b"")
        self._last = buf[-200:]
        return buf

    def _get(self):
        head = self._read(3)
        n = head[1] | head[2] << 8
        try:
            return head[:1], self._read(n) if n else b""
        except AgentError as err:
            raise AgentError(f"{err}\n(after {head!r})") from None

    def _died(self, seen=b""):
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        rest = self._last + seen + (self._out.read() or b"")
        err = self.proc.stderr.read().decode(errors="replace")
        # some ports print tracebacks on stdout: show what came instead of records
        raise AgentError(f"{self.runtime} boat process died (exit {self.proc.returncode}):\n"
                         f"{err}{rest.decode(errors='replace')[-2000:]}")

    # --- agent ------------------------------------------------------------------
    def start(self, system_id=None, key=None, wrap_in_ms=None):
        if system_id is not None:   # the old runner interface
            self.system_id, self.key = system_id, key
            self.wrap_in_ms = wrap_in_ms
        k = self.key
        cfg = {"system_id": self.system_id, "key": k.hex() if k else None,
               "wrap_in_ms": self.wrap_in_ms, "start_ticks": self.start_ticks,
               "uart_any_one": self.uart_any_one}
        payload = json.dumps(cfg).encode()
        self._write(b"I" + struct.pack("<H", len(payload)) + payload)
        tag, payload = self._get()
        if tag != b"R":
            self._died(tag + payload)
        self.info = json.loads(payload)
        self.info["kind"] = self.kind
        want = EXPECT_BITS.get(self.runtime)
        if want and self.info.get("maxsize_bits") != want:
            self.close()
            raise AgentError(f"{self.runtime} agent: sys.maxsize is {self.info.get('maxsize_bits')}-bit, "
                             f"expected the {want}-bit port")
        return self.info

    def send_step(self, dt_ms, rx):
        check_step_args(self.kind, dt_ms, rx)
        rx = bytes(rx)
        data = b""
        while len(rx) > 0xFFFF - 4:   # what does not fit one S record goes ahead in U records
            data += b"U" + struct.pack("<H", 0xFFFF) + rx[:0xFFFF]
            rx = rx[0xFFFF:]
        data += b"S" + struct.pack("<HI", 4 + len(rx), dt_ms) + rx
        self._write(data)

    def finish_step(self):
        tx = b""
        while True:
            tag, payload = self._get()
            if tag == b"U":
                tx += payload
            elif tag == b"M":
                left, right, state, failsafe, _ticks, pl, pr = _M.unpack(payload)
                return Observation(tx, left, right, state, failsafe, (_pulse_us(pl), _pulse_us(pr)))
            else:
                self._died(tag + payload)

    def jump_ms(self, ms):
        self._write(b"J" + struct.pack("<HI", 4, int(ms)))

    def close(self):
        if self.proc.poll() is None:
            try:
                self._in.write(b"Q\x00\x00")
                self._in.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for f in (self._out, self.proc.stdout, self.proc.stderr):
            if f and not f.closed:
                f.close()
