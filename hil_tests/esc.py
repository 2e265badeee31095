"""Bidirectional RC ESC: the pulse width a boat drives -> a propeller speed command.

Both boats drive RC-style ESCs at 50 Hz with 1500 us neutral and +-400 us
full scale (``PWM_NEUTRAL_US`` / ``PWM_SPAN_US`` in the boats' config). A
real car/boat ESC of that kind:

* treats pulses within ``dead_band_us`` of neutral as stop;
* saturates beyond ``span_us`` from neutral;
* stops the motor when valid pulses stop for ``signal_timeout_s`` (a pin
  that is not an output, a timer not running, a board in reset) and then
  wants neutral for ``arm_s`` before it drives again (the arming beep); it
  also starts disarmed, so a boat must send neutral first;
* ignores pulses outside ``valid_us`` (glitches, a 10 ms half-duty PWM): it
  holds what it was doing until the signal timeout.

Between dead band and full scale the command is linear:
``(|pulse - neutral| - dead_band) / (span - dead_band)`` with the pulse's sign.

``Esc.command(pulse_us, t_s)`` is vectorised over boats (numpy arrays of
any shape, compiled loop); ``pulse_us`` NaN means no pulse on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

NEUTRAL_US = 1500.0
SPAN_US = 400.0


@dataclass(frozen=True)
class EscParams:
    neutral_us: float = NEUTRAL_US
    span_us: float = SPAN_US           # pulse offset for full speed (one direction)
    dead_band_us: float = 20.0         # |pulse - neutral| below this: stop
    valid_us: tuple = (800.0, 2200.0)  # pulses outside are ignored (held until the timeout)
    signal_timeout_s: float = 0.1      # no valid pulse this long: motor off, disarmed
    arm_s: float = 0.5                 # neutral this long (re-)arms it

    def validate(self):
        lo, hi = self.valid_us
        if not (0 <= self.dead_band_us < self.span_us and lo < self.neutral_us < hi
                and self.signal_timeout_s > 0 and self.arm_s >= 0):
            raise ValueError(f"ESC parameters inconsistent: {self}")
        return self


def permille_to_pulse_us(permille):
    """What the MicroPython boat puts on the wire for a per-mille command:
    hw_machine.Motor's ``NEUTRAL + permille * SPAN // MAX``, a floor division
    (-1 per mille is 1499 us). The firmware's own pulses are read at its pins."""
    p = np.clip(np.asarray(permille, dtype=float), -1000, 1000)
    return NEUTRAL_US + np.floor(p * SPAN_US / 1000.0)


@numba.njit(cache=True)
def _command(pulse, t, pp, armed, last_valid, neutral_since, held, out):
    neutral, span, band, lo, hi, timeout, arm = pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6]
    for i in range(pulse.shape[0]):
        p = pulse[i]
        valid = math.isfinite(p) and lo <= p <= hi
        if valid:
            last_valid[i] = t
        if t - last_valid[i] > timeout:          # signal lost: off and disarmed
            armed[i] = False
            neutral_since[i] = np.nan
            held[i] = 0.0
            out[i] = 0.0
            continue
        if not valid:                            # a glitch: ignored, keep doing the same
            out[i] = held[i]
            continue
        delta = p - neutral
        cmd = 0.0
        if abs(delta) < band:
            if math.isnan(neutral_since[i]):
                neutral_since[i] = t
            if t - neutral_since[i] >= arm:
                armed[i] = True
        else:
            neutral_since[i] = np.nan
            mag = min(max((abs(delta) - band) / (span - band), 0.0), 1.0)
            cmd = mag if delta > 0 else -mag
        held[i] = cmd if armed[i] else 0.0
        out[i] = held[i]


class Esc:
    """ESCs of any shape of array (one per thruster)."""

    def __init__(self, shape, params=EscParams()):
        self.p = params.validate()
        self.shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)
        self.armed = np.zeros(self.shape, dtype=bool)
        self.last_valid_s = np.full(self.shape, -np.inf)
        self.neutral_since_s = np.full(self.shape, np.nan)
        self.held = np.zeros(self.shape)
        self._pp = np.array([params.neutral_us, params.span_us, params.dead_band_us,
                             params.valid_us[0], params.valid_us[1], params.signal_timeout_s,
                             params.arm_s], dtype=float)

    def command(self, pulse_us, t_s):
        """Normalised propeller command (-1..1) for the pulses seen at ``t_s`` seconds."""
        pulse = np.ascontiguousarray(pulse_us, dtype=float)
        if pulse.shape != self.shape:
            raise ValueError(f"Esc.command: pulse_us has shape {pulse.shape}, expected {self.shape}")
        out = np.empty(self.shape)
        _command(pulse.reshape(-1), float(t_s), self._pp, self.armed.reshape(-1),
                 self.last_valid_s.reshape(-1), self.neutral_since_s.reshape(-1),
                 self.held.reshape(-1), out.reshape(-1))
        return out
