"""The "host" agent: the MicroPython boat code imported into this CPython process.

No child process and no pipe: ``onboard/flotboat`` is imported directly with
the CPython stand-ins of ``onboard/host/cpython_shim.py`` (``micropython.const``,
MicroPython's ticks arithmetic with the 32-bit boards' 2**30 ms period), on
the host hardware of ``flotboat/hw_host.py`` (a UART the agent fills and
drains, motors that remember their command, a clock the agent advances).
It runs exactly what ``onboard/host/driver.py`` runs for the "cpython" kind,
so the two give the same bytes and motors; it is the fastest kind.

Importing puts the onboard modules on ``sys.path`` under their own names
(``flotboat``, ``mavlink_table``, ``cpython_shim``) and a ``micropython``
module with ``const`` into ``sys.modules``, as the onboard code expects.
Several boats share the modules (which hold no state) but nothing else.
"""

import sys

from .base import BUILD, HOST, NAN, ONBOARD, Agent, AgentError, Observation, check_step_args
from .base import ensure_table

_loaded = {}


def _onboard():
    """(Boat class, hw_host module, ticks_add, ticks_diff), imported once."""
    if not _loaded:
        ensure_table()
        for p in (str(BUILD), str(ONBOARD), str(HOST)):
            if p not in sys.path:
                sys.path.insert(0, p)
        import cpython_shim
        import pin_stand_in

        cpython_shim.install()
        from flotboat import hw_host
        from flotboat.boat import Boat

        if not str(sys.modules["flotboat"].__file__).startswith(str(ONBOARD)):
            raise AgentError(f"host agent: 'flotboat' imported from {sys.modules['flotboat'].__file__}, "
                             f"not {ONBOARD}")
        _loaded.update(Boat=Boat, hw=hw_host, add=cpython_shim.ticks_add,
                       diff=cpython_shim.ticks_diff, pins=pin_stand_in,
                       motor=pin_stand_in.motor_class(cpython_shim.ticks_add, cpython_shim.ticks_diff))
    return _loaded


class HostAgent(Agent):
    """The boat code on CPython in this process.

    Options: ``wrap_in_ms`` (start the tick counter that many ms before it
    wraps), ``start_ticks`` (start it there), ``uart_any_one`` (UART.any()
    says 1, not the count, as some ports do), ``every_pass`` (run the boat's
    loop on every step, not only when it is due).

    A step that brings no bytes within the boat's ``idle_ms()`` of its last
    pass only advances its clock: that loop pass would change nothing but the uptime it
    adds up (which the next pass adds all the same), so the motors, state and
    (empty) output are those of the last pass. At 50 boats this skips about
    half of the passes; ``every_pass=True`` gives the same record to the bit
    (tests/test_hil_fast_paths.py).
    """

    kind = "host"

    def __init__(self, system_id=3, key=None, wrap_in_ms=None, start_ticks=None, uart_any_one=False,
                 every_pass=False):
        if key is not None and len(key) != 32:
            raise AgentError(f"host agent: key has {len(key)} bytes, a MAVLink signing key has 32")
        self.system_id = system_id
        self.key = key
        self.wrap_in_ms = wrap_in_ms
        self.start_ticks = start_ticks
        self.uart_any_one = uart_any_one
        self.boat = None
        self._pending = None
        self.every_pass = bool(every_pass)
        self._idle_ms = 0           # the boat's idle_ms() after its last pass
        self._owed_ms = 0           # ms of the steps skipped since (not yet on its clock)
        self._idle = None           # what a skipped pass reports

    def start(self):
        m = _onboard()
        add = m["add"]
        period = add(0, -1) + 1
        if self.start_ticks is not None:
            start = add(0, int(self.start_ticks))
        else:
            start = add(0, -int(self.wrap_in_ms or 0))
        hw = m["hw"]
        self.uart = hw.HostUart(bool(self.uart_any_one))
        self.left = m["pins"].PinMotor(m["motor"], "left")
        self.right = m["pins"].PinMotor(m["motor"], "right")
        self.clock = hw.HostClock(add, m["diff"], start)
        self.boat = m["Boat"](self.uart, self.left, self.right, self.clock, self.system_id, self.key)
        return {"runtime": sys.implementation.name, "kind": self.kind, "start": start,
                "period": period, "maxsize_bits": 64 if sys.maxsize > (1 << 32) else 32}

    def send_step(self, dt_ms, rx):
        self._pending = self.step(dt_ms, rx)

    def step(self, dt_ms, rx):
        """``send_step`` and ``finish_step`` in one call: in this process nothing runs in
        parallel, so the world steps a host agent this way (one call a boat a step less)."""
        boat = self.boat
        if boat is None:
            raise AgentError("host agent: step before start()")
        if type(dt_ms) is not int or not 0 < dt_ms < 1 << 29 or type(rx) is not bytes:
            check_step_args(self.kind, dt_ms, rx)     # (what it accepts without a word, too)
        owed = self._owed_ms + dt_ms
        if not rx and not self.uart.rx and not self.every_pass:
            idle = self._idle_ms
            if idle is None:        # asked at the first quiet step after a pass (the boat's
                idle = self._idle_ms = boat.idle_ms()    # state is still that pass's)
            if owed < idle:
                # nothing came, nothing is left unread (uart_any_one: 256 reads a pass
                # at most) and nothing is due: the pass would change nothing the world
                # sees; the clock catches up at the next pass (ticks_add of the sum)
                self._owed_ms = owed
                return self._idle
        self._owed_ms = 0
        self.clock.advance(owed)
        if rx:
            self.uart.inject(rx)
        boat.step()
        left, right = self.left, self.right
        pl, pr = left.pulse_ns(), right.pulse_ns()
        tx, lv, rv, st, fs = self.uart.take_tx(), left.value, right.value, boat.state(), boat.failsafe
        pulse = (NAN if pl < 0 else pl / 1000.0, NAN if pr < 0 else pr / 1000.0)
        last = self._idle
        self._idle_ms = None
        if (not tx and last is not None and last.left == lv and last.right == rv and last.state == st
                and last.failsafe == fs and last.pulse_us == pulse):
            return last             # what the last pass said (most passes with bytes): no new object
        out = Observation(tx, lv, rv, st, fs, pulse)
        self._idle = out if not tx else Observation(b"", lv, rv, st, fs, pulse)
        return out

    def finish_step(self):
        out, self._pending = self._pending, None
        if out is None:
            raise AgentError("host agent: finish_step without send_step")
        return out

    def jump_ms(self, ms):
        self.clock.advance(self._owed_ms + int(ms))
        self._owed_ms = 0
        self._idle_ms = 0           # (its deadlines may all have passed)

    def close(self):
        self.boat = None
