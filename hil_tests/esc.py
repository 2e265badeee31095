"""Bidirectional RC ESC: the pulse width a boat drives -> a propeller speed command.

Both boats drive RC-style ESCs at 50 Hz with 1500 us neutral and +-400 us
full scale (``PWM_NEUTRAL_US`` / ``PWM_SPAN_US`` in the boats' config). A
real car/boat ESC of that kind:

* treats pulses within ``dead_band_us`` of neutral as stop;
* saturates beyond ``full_us`` from neutral;
* stops the motor when pulses stop for ``signal_timeout_s`` (a pin that is
  not an output, a timer not running, a board in reset) and then wants
  neutral for ``arm_s`` before it drives again (the arming beep);
* ignores pulses outside ``valid_us`` (glitches, a 10 ms half-duty PWM).

``Esc.command(pulse_us, t_s)`` is vectorised over boats (numpy arrays);
``pulse_us`` NaN means no pulse on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEUTRAL_US = 1500.0
SPAN_US = 400.0


@dataclass(frozen=True)
class EscParams:
    neutral_us: float = NEUTRAL_US
    span_us: float = SPAN_US           # pulse offset for full speed (one direction)
    dead_band_us: float = 20.0         # |pulse - neutral| below this: stop
    valid_us: tuple = (800.0, 2200.0)  # pulses outside are ignored (as no signal)
    signal_timeout_s: float = 0.1      # no valid pulse this long: motor off, disarmed
    arm_s: float = 0.5                 # neutral this long (re-)arms it


def permille_to_pulse_us(permille):
    """What both boats put on the wire for a per-mille command (hw_machine.Motor)."""
    p = np.clip(np.asarray(permille, dtype=float), -1000, 1000)
    return NEUTRAL_US + np.trunc(p * SPAN_US / 1000.0)


class Esc:
    """``n`` ESCs (one per thruster, any shape of array)."""

    def __init__(self, shape, params=EscParams()):
        self.p = params
        self.armed = np.zeros(shape, dtype=bool)
        self.last_valid_s = np.full(shape, -np.inf)
        self.neutral_since_s = np.full(shape, np.nan)

    def command(self, pulse_us, t_s):
        """Normalised propeller command (-1..1) for the pulses seen at ``t_s``."""
        p = self.p
        pulse = np.asarray(pulse_us, dtype=float)
        valid = np.isfinite(pulse) & (pulse >= p.valid_us[0]) & (pulse <= p.valid_us[1])
        self.last_valid_s = np.where(valid, t_s, self.last_valid_s)
        lost = (t_s - self.last_valid_s) > p.signal_timeout_s
        self.armed &= ~lost
        off = np.where(valid, np.abs(pulse - p.neutral_us) < p.dead_band_us, False)
        self.neutral_since_s = np.where(off & np.isnan(self.neutral_since_s), t_s,
                                        np.where(off, self.neutral_since_s, np.nan))
        self.armed |= off & (t_s - np.nan_to_num(self.neutral_since_s, nan=np.inf) >= p.arm_s)
        delta = np.where(valid, pulse - p.neutral_us, 0.0)
        mag = np.clip((np.abs(delta) - p.dead_band_us) / (p.span_us - p.dead_band_us), 0.0, 1.0)
        cmd = np.sign(delta) * mag
        return np.where(self.armed & valid & ~off, cmd, 0.0)
