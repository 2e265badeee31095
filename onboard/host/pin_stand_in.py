"""A stand-in ``machine`` (Pin, PWM) so that the boat's real motor driver runs on the host.

Host/test layer only (never deployed).  ``motor_class()`` imports
``flotboat.hw_machine`` with this module standing in for ``machine`` (and,
under CPython, a ``time`` with MicroPython's ticks functions), so its
``Motor`` computes and sets the pulse exactly as on a board; the stand-in
PWM remembers ``duty_ns``, which is what the harness reads "at the pin".
``PinMotor`` is what the boat drives: it keeps the per-mille command (as
``hw_host.HostMotor`` does) and passes it to ``hw_machine.Motor``.
Runs under CPython, unix MicroPython and the WebAssembly port.
"""

import sys


class Pin:
    def __init__(self, pin_id, *args, **kwargs):
        self.id = pin_id


class PWM:
    """Remembers frequency and pulse width; ``None``: no pulse on the pin."""

    def __init__(self, pin, freq=None, duty_ns=None):
        self.pin = pin
        self.hz = freq
        self.ns = duty_ns

    def freq(self, hz=None):
        if hz is None:
            return self.hz
        self.hz = hz

    def duty_ns(self, ns=None):
        if ns is None:
            return self.ns
        self.ns = ns

    def deinit(self):
        self.ns = None


class _Machine:
    pass


_Machine.Pin = Pin
_Machine.PWM = PWM


def motor_class(ticks_add=None, ticks_diff=None):
    """``flotboat.hw_machine.Motor`` imported over the stand-ins (once)."""
    names = ("machine", "time") if sys.implementation.name != "micropython" else ("machine",)
    saved = {}
    for name in names:
        saved[name] = sys.modules.get(name)
    sys.modules["machine"] = _Machine
    if "time" in names:
        class _Time:
            pass
        _Time.ticks_ms = staticmethod(lambda: 0)
        _Time.ticks_add = staticmethod(ticks_add)
        _Time.ticks_diff = staticmethod(ticks_diff)
        sys.modules["time"] = _Time
    try:
        from flotboat import hw_machine
    finally:
        for name in names:
            if saved[name] is None:
                del sys.modules[name]
            else:
                sys.modules[name] = saved[name]
    return hw_machine.Motor


class PinMotor:
    def __init__(self, motor_cls, pin):
        self.value = 0
        self.motor = motor_cls(pin)

    def set(self, permille):
        self.value = permille
        self.motor.set(permille)

    def pulse_ns(self):
        """Pulse width on the pin, ns; -1 when none is set."""
        ns = self.motor.pwm.ns         # the pin's state (what duty_ns() returns)
        return -1 if ns is None else ns
