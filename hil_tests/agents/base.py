"""What every boat agent is: the contract the lockstep world calls, and its output.

An agent hosts one boat implementation (the MicroPython boat code on some
runtime, or the Arduino firmware under simavr) and runs it on the world's
clock::

    agent = make_agent(kind, system_id=3, key=None, **opts)
    info = agent.start()           # boots the boat; dict of runtime facts
    out = agent.step(dt_ms, rx)    # rx: bytes arriving at the boat's UART during
                                   # the step; the boat runs dt_ms of ITS clock
    agent.close()

``step`` is ``send_step`` (hand the bytes and the clock advance over) then
``finish_step`` (collect what came out); ``step_many`` sends to every agent
before it waits for any, so boats in child processes run in parallel.

Paths (``ROOT``, ``ONBOARD`` ...) are those of this checkout: the onboard code
and the firmware build are not part of the installed package.  ``ONBOARD`` is
``$FLOTILLA_ONBOARD_DIR`` when that is set (a mutant's copy of onboard/).
"""

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# FLOTILLA_ONBOARD_DIR: another copy of onboard/ to run instead (the boat's
# mutation testing, boat_mutants/, points it at one mutant's copy)
ONBOARD = Path(os.environ.get("FLOTILLA_ONBOARD_DIR") or ROOT / "onboard")
HOST = ONBOARD / "host"
BUILD = ROOT / "build" / "onboard"
FIRMWARE_SIM = ROOT / "firmware" / "sim"

NAN = float("nan")

# hw_machine.Motor's mapping, as the boats' config has it (onboard/flotboat/config.py,
# firmware/flotboat/config.h): checked against config.py by tests/test_hil_agents.py
PWM_NEUTRAL_US = 1500
PWM_SPAN_US = 400
MAX_THRUST_PERMILLE = 1000


class AgentError(RuntimeError):
    """An agent could not start, its runtime is not the one asked for, or its
    process died or broke the protocol (one line says which)."""


@dataclass
class Observation:
    """What a boat did during one step.

    ``tx``: bytes it wrote to its UART; ``left`` / ``right``: the thrust
    commands, per mille (-1000..1000); ``pulse_us``: (left, right) high time of
    the pulse on each motor pin in microseconds, NaN when that pin carries no
    pulse; ``state`` / ``failsafe``: FLOTILLA_BOAT_STATE and failsafe bits when
    the runtime can report them (None for the firmware, which only says so in
    its telemetry).  ``extra``: runtime-specific facts (the firmware's
    ``resets``, ``reset_mcusr``, ``period_us``, ``sim_us``).
    """

    tx: bytes
    left: int
    right: int
    state: int | None = None
    failsafe: int | None = None
    pulse_us: tuple = (NAN, NAN)
    extra: dict = field(default_factory=dict)


def permille_to_pulse_us(permille):
    """The pulse width (us, an integer as float) hw_machine.Motor puts on the pin
    for a per-mille command: clamped, then NEUTRAL + permille * SPAN // MAX
    (floor division, as MicroPython does it)."""
    p = max(-MAX_THRUST_PERMILLE, min(MAX_THRUST_PERMILLE, int(permille)))
    return float(PWM_NEUTRAL_US + p * PWM_SPAN_US // MAX_THRUST_PERMILLE)


def pulses_equal(a, b):
    """Same pulse pair, NaN (no pulse) equal to NaN."""
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b))


class Agent:
    """Base of every agent kind; subclasses implement start, send_step,
    finish_step, close (and jump_ms where the runtime can)."""

    kind = "?"

    def start(self):
        raise NotImplementedError

    def send_step(self, dt_ms, rx):
        raise NotImplementedError

    def finish_step(self):
        raise NotImplementedError

    def step(self, dt_ms, rx):
        self.send_step(dt_ms, rx)
        return self.finish_step()

    def jump_ms(self, ms):
        """Advance the boat's tick counter by ms (< 2**29) without running it."""
        raise AgentError(f"{self.kind} agent: jump_ms is not supported")

    def close(self):
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def check_step_args(kind, dt_ms, rx):
    """Fail fast on a step the boat cannot take (one clear line)."""
    if not isinstance(dt_ms, int) or isinstance(dt_ms, bool) or not 0 < dt_ms < 1 << 29:
        raise AgentError(f"{kind} agent: dt_ms must be an int in 1..2**29-1 ms, got {dt_ms!r}")
    if not isinstance(rx, (bytes, bytearray, memoryview)):
        raise AgentError(f"{kind} agent: rx must be bytes, got {type(rx).__name__}")


_table_done = []


def table_key():
    """What build/onboard/mavlink_table.py is made from: the dialect's cache key (its XML
    files, pymavlink's version, the wire protocol) and the source of drivers/mavlink/*.py
    (the table's generator and the protocol and switching constants it copies)."""
    import hashlib

    from drivers.mavlink import codegen

    h = hashlib.sha256(codegen.cache_key().encode())
    for src in sorted(codegen.HERE.glob("*.py")):
        h.update(src.name.encode() + b"\0" + src.read_bytes())
    return h.hexdigest()


def ensure_table():
    """build/onboard/mavlink_table.py from the dialect (atomic; checked once per process).

    Building it takes about 0.4 s (the dialect's bindings and pymavlink's XML parser),
    so a table whose first line names :func:`table_key` is kept as it is."""
    target = BUILD / "mavlink_table.py"
    if _table_done:
        return target
    from drivers.mavlink.onboard_table import build_table, render_table

    head = f"# table key {table_key()}\n"
    if target.is_file():
        with open(target) as fh:
            if fh.readline() == head:
                _table_done.append(True)
                return target
    BUILD.mkdir(parents=True, exist_ok=True)
    tmp = BUILD / f".mavlink_table.{os.getpid()}.py"
    tmp.write_text(head + render_table(build_table()))
    os.replace(tmp, target)
    _table_done.append(True)
    return target
