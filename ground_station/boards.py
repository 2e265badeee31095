"""The MicroPython boards a boat runs on: which pins exist, which are taken, the default wiring.

``flotilla onboard stage|deploy --board NAME`` checks the wiring against the
board before anything is written, so that a pin the board does not have, a
pin wired to its flash or PSRAM, an input-only pin used as an output, or the
REPL's UART is one line at the desk rather than a boat that never starts.

The facts come from the chips' datasheets and the boards' pinouts:

* ESP32 (WROOM modules): GPIO 0..39 less 20, 24 and 28..31; 6..11 drive the
  SPI flash; 34..39 are inputs only. UART 0 is the REPL. WROVER modules also
  give 16 and 17 to the PSRAM, the classic defaults' UART pins.
* ESP32-S3: GPIO 0..21 and 26..48; 26..32 drive the flash (33..37 too on
  octal-PSRAM modules, taken here as reserved); 19 and 20 are the USB pins.
* ESP32-C3: GPIO 0..21; 12..17 drive the flash; 18 and 19 are USB; 20 and 21
  are UART 0, the REPL.
* RP2040 (Raspberry Pi Pico): GPIO 0..29, where 23, 24, 25 and 29 are the
  board's own (regulator mode, VBUS sense, LED, VSYS sense); each UART has
  fixed pins (UART 0 TX 0/12/16/28, RX 1/13/17/29; UART 1 TX 4/8/20, RX
  5/9/21).
"""

from __future__ import annotations

from .errors import UsageError


class Board:
    """One board: its GPIOs, what is reserved and why, the UARTs a boat may use, defaults."""

    def __init__(self, name, title, gpios, reserved, input_only, uarts, defaults, uart_pins=None):
        self.name = name
        self.title = title
        self.gpios = frozenset(gpios)
        self.reserved = dict(reserved)            # pin -> why it cannot be used
        self.input_only = frozenset(input_only)
        self.uarts = dict(uarts)                  # usable UART id -> None, or why it is not
        self.defaults = dict(defaults)            # uart_id, tx_pin, rx_pin, left_pin, right_pin
        self.uart_pins = uart_pins                # {uart id: (tx pins, rx pins)} where fixed

    def check(self, uart_id, tx_pin, rx_pin, left_pin, right_pin):
        """Raise UsageError naming the flag and the problem; return None when the wiring fits."""
        where = f"--board {self.name} ({self.title})"
        if uart_id not in self.uarts:
            raise UsageError(f"--uart-id {uart_id}: {where} has UARTs {', '.join(map(str, sorted(self.uarts)))}")
        if self.uarts[uart_id]:
            raise UsageError(f"--uart-id {uart_id}: {self.uarts[uart_id]} on {where}")
        wiring = (("--tx-pin", tx_pin, True), ("--rx-pin", rx_pin, False),
                  ("--left-pin", left_pin, True), ("--right-pin", right_pin, True))
        seen = {}
        for flag, pin, output in wiring:
            if pin not in self.gpios:
                raise UsageError(f"{flag} {pin}: {where} has no GPIO {pin} "
                                 f"(it has {_ranges(self.gpios)})")
            if pin in self.reserved:
                raise UsageError(f"{flag} {pin}: GPIO {pin} {self.reserved[pin]} on {where}")
            if output and pin in self.input_only:
                raise UsageError(f"{flag} {pin}: GPIO {pin} is input only on {where}; "
                                 f"{flag[2:-4]} needs an output")
            if pin in seen:
                raise UsageError(f"{flag} {pin}: GPIO {pin} is already the {seen[pin]} pin")
            seen[pin] = flag[2:-4]
        if self.uart_pins is not None:
            txs, rxs = self.uart_pins[uart_id]
            if tx_pin not in txs or rx_pin not in rxs:
                raise UsageError(f"--tx-pin {tx_pin} --rx-pin {rx_pin}: UART {uart_id} of {where} "
                                 f"is on TX {'/'.join(map(str, txs))} and RX {'/'.join(map(str, rxs))}")


def _ranges(pins):
    pins = sorted(pins)
    out, start = [], pins[0]
    for a, b in zip(pins, pins[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}..{a}")
            start = b
    return ", ".join(out)


_FLASH = "drives the SPI flash"
_PSRAM = "drives the PSRAM"
_USB = "is a USB data pin"
_REPL = "UART 0 is the REPL console (mpremote talks to the board through it)"


def _esp32(name, title, psram):
    reserved = {p: _FLASH for p in range(6, 12)}
    defaults = {"uart_id": 2, "tx_pin": 17, "rx_pin": 16, "left_pin": 25, "right_pin": 26}
    if psram:
        reserved.update({16: _PSRAM, 17: _PSRAM})
        defaults.update(tx_pin=32, rx_pin=33)
    gpios = set(range(0, 40)) - {20, 24, 28, 29, 30, 31}
    return Board(name, title, gpios, reserved, range(34, 40), {0: _REPL, 1: None, 2: None}, defaults)


BOARDS = {b.name: b for b in (
    _esp32("esp32", "classic ESP32, WROOM module", psram=False),
    _esp32("esp32-wrover", "classic ESP32, WROVER module with PSRAM", psram=True),
    Board("esp32s3", "ESP32-S3",
          set(range(0, 22)) | set(range(26, 49)),
          {**{p: _FLASH for p in range(26, 33)}, **{p: _PSRAM + " (octal-PSRAM modules)" for p in range(33, 38)},
           19: _USB, 20: _USB},
          (), {0: _REPL, 1: None, 2: None},
          {"uart_id": 1, "tx_pin": 17, "rx_pin": 18, "left_pin": 4, "right_pin": 5}),
    Board("esp32c3", "ESP32-C3",
          range(0, 22),
          {**{p: _FLASH for p in range(12, 18)}, 18: _USB, 19: _USB,
           20: "is UART 0 (the REPL) RX", 21: "is UART 0 (the REPL) TX"},
          (), {0: _REPL, 1: None},
          {"uart_id": 1, "tx_pin": 6, "rx_pin": 7, "left_pin": 4, "right_pin": 5}),
    Board("rp2040", "RP2040, Raspberry Pi Pico",
          range(0, 30),
          {23: "sets the Pico's regulator mode", 24: "senses VBUS on the Pico",
           25: "drives the Pico's LED", 29: "senses VSYS on the Pico"},
          (), {0: None, 1: None},
          {"uart_id": 0, "tx_pin": 0, "rx_pin": 1, "left_pin": 2, "right_pin": 3},
          uart_pins={0: ((0, 12, 16, 28), (1, 13, 17, 29)), 1: ((4, 8, 20), (5, 9, 21))}),
)}
DEFAULT_BOARD = "esp32"


def wiring(board_name, uart_id=None, tx_pin=None, rx_pin=None, left_pin=None, right_pin=None):
    """The checked wiring {uart_id, tx_pin, rx_pin, left_pin, right_pin}: the board's defaults
    where None. Raises UsageError (one line) when it does not fit the board."""
    if board_name not in BOARDS:
        raise UsageError(f"--board {board_name}: known boards are {', '.join(BOARDS)}")
    board = BOARDS[board_name]
    given = {"uart_id": uart_id, "tx_pin": tx_pin, "rx_pin": rx_pin, "left_pin": left_pin,
             "right_pin": right_pin}
    out = {k: (board.defaults[k] if v is None else int(v)) for k, v in given.items()}
    board.check(**out)
    return out
