"""Boot entry of a boat (copied to the board's root by `flotilla onboard deploy`).

Identity and wiring come from boat_id.py, written by the deploy command:
SYSTEM_ID, KEY (32 bytes or None), UART_ID, TX_PIN, RX_PIN,
LEFT_PIN, RIGHT_PIN.  Motors are set to neutral on any exit (Ctrl-C, error).
"""

import time

import boat_id as ID
from flotboat import config as C
from flotboat import hw_machine as HW
from flotboat.boat import Boat


def run():
    left = HW.Motor(ID.LEFT_PIN)
    right = HW.Motor(ID.RIGHT_PIN)
    try:
        uart = HW.Uart(ID.UART_ID, ID.TX_PIN, ID.RX_PIN)
        boat = Boat(uart, left, right, HW.Clock(), ID.SYSTEM_ID, ID.KEY)
        dog = HW.Watchdog()
        while True:
            boat.step()
            dog.feed()
            time.sleep_ms(C.LOOP_SLEEP_MS)
    finally:
        left.set(0)
        right.set(0)


run()
