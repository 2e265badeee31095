"""Real-board hardware: machine.UART to the XBee, two PWM ESC outputs, time.ticks_ms.

The only module that imports ``machine``.  Pin and UART numbers are
arguments (board specific, given by main.py).
"""

import time

import machine

from flotboat import config as C


class Uart:
    def __init__(self, uart_id, tx_pin=None, rx_pin=None, baud=C.UART_BAUD):
        kw = {"baudrate": baud, "bits": 8, "parity": None, "stop": 1, "rxbuf": C.UART_RXBUF_BYTES}
        if tx_pin is not None:
            kw["tx"] = machine.Pin(tx_pin)
            kw["rx"] = machine.Pin(rx_pin)
        self.u = machine.UART(uart_id, **kw)

    def any(self):
        return self.u.any()

    def read(self, n):
        return self.u.read(n)

    def write(self, b):
        return self.u.write(b)


class Motor:
    """One bidirectional ESC on an RC PWM pin: -1000..1000 per mille -> pulse width."""

    def __init__(self, pin):
        # born at neutral: a PWM made without a duty starts at the port's
        # default (half duty on some: a 10 ms pulse) until the first set()
        self.pwm = machine.PWM(machine.Pin(pin), freq=C.PWM_FREQ_HZ,
                               duty_ns=C.PWM_NEUTRAL_US * 1000)

    def set(self, permille):
        if permille > C.MAX_THRUST_PERMILLE:
            permille = C.MAX_THRUST_PERMILLE
        elif permille < -C.MAX_THRUST_PERMILLE:
            permille = -C.MAX_THRUST_PERMILLE
        us = C.PWM_NEUTRAL_US + permille * C.PWM_SPAN_US // C.MAX_THRUST_PERMILLE
        self.pwm.duty_ns(us * 1000)


class Watchdog:
    """machine.WDT: reset the board when the loop stops feeding it."""

    def __init__(self, timeout_ms=C.WATCHDOG_MS):
        self.wdt = machine.WDT(timeout=timeout_ms)

    def feed(self):
        self.wdt.feed()


class Clock:
    ticks_ms = staticmethod(time.ticks_ms)
    ticks_add = staticmethod(time.ticks_add)
    ticks_diff = staticmethod(time.ticks_diff)
