"""Boot entry of a boat (copied to the board's root by `flotilla onboard deploy`).

Identity and wiring come from boat_id.py, written by the deploy command:
SYSTEM_ID, KEY (32 bytes or None), UART_ID, TX_PIN, RX_PIN,
LEFT_PIN, RIGHT_PIN.  Motors are set to neutral on any exit (Ctrl-C, error).

The way in (docs/onboard.md "Re-deploying"): the watchdog cannot be stopped
once started, so for BOOT_HOLD_MS after every boot nothing is started, and a
Ctrl-C on the USB REPL in that window (what `flotilla onboard deploy` sends),
or a file HOLD_FILE on the board's root, holds the board: no watchdog, no
boat loop, the REPL free for a copy; `machine.reset()` runs the boat again.
The e-stop latch survives resets in the file ESTOP_LATCH_FILE.
"""

import os
import time

import boat_id as ID
from flotboat import config as C
from flotboat import hw_machine as HW
from flotboat.boat import Boat
from flotboat.latch import FileLatch

HOLD_FILE = "flotilla_hold"          # on the board's root: held at every boot
ESTOP_LATCH_FILE = "estop.latch"     # the e-stop latch across resets (flotboat/latch.py)
HELD = "flotilla: held at boot: no watchdog, no boat loop (machine.reset() runs the boat)"


def held(window_ms=C.BOOT_HOLD_MS):
    """True when the boat must not start: HOLD_FILE exists, or Ctrl-C within window_ms."""
    try:
        try:
            os.stat(HOLD_FILE)
            return True
        except OSError:
            pass
        print("flotilla: boat starts in", window_ms, "ms; Ctrl-C now holds it")
        t0 = time.ticks_ms()
        while time.ticks_diff(time.ticks_ms(), t0) < window_ms:
            time.sleep_ms(10)
    except KeyboardInterrupt:
        return True
    return False


def run():
    left = HW.Motor(ID.LEFT_PIN)
    right = HW.Motor(ID.RIGHT_PIN)
    try:
        uart = HW.Uart(ID.UART_ID, ID.TX_PIN, ID.RX_PIN)
        boat = Boat(uart, left, right, HW.Clock(), ID.SYSTEM_ID, ID.KEY,
                    FileLatch(ESTOP_LATCH_FILE))
        dog = HW.Watchdog()
        print("flotilla: boat running, watchdog on")
        while True:
            boat.step()
            dog.feed()
            time.sleep_ms(C.LOOP_SLEEP_MS)
    finally:
        left.set(0)
        right.set(0)


if held():
    print(HELD)
else:
    run()
