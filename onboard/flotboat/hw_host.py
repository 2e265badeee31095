"""Host hardware for tests: a UART fed and drained by the harness, motors that
remember their command, and a clock the harness advances.

``ticks_add`` / ``ticks_diff`` are the runtime's own (``time`` on MicroPython,
the CPython stand-ins of ``onboard/host/cpython_shim.py`` under CPython), so
wrap-around behaves as on the runtime under test.
"""


class HostUart:
    """``any_one=True``: ``any()`` says 1 whenever bytes wait, as machine.UART
    may on some ports ("may return 1 even if there is more")."""

    def __init__(self, any_one=False):
        self.rx = bytearray()
        self.tx = bytearray()
        self.any_one = any_one

    def any(self):
        if self.any_one and self.rx:
            return 1
        return len(self.rx)

    def read(self, n):
        if not self.rx:
            return None
        data = bytes(self.rx[:n])
        self.rx = self.rx[n:]
        return data

    def write(self, b):
        self.tx.extend(b)
        return len(b)

    # harness side
    def inject(self, data):
        self.rx.extend(data)

    def take_tx(self):
        if not self.tx:
            return b""
        data = bytes(self.tx)
        self.tx = bytearray()
        return data


class HostMotor:
    def __init__(self):
        self.value = 0

    def set(self, permille):
        self.value = permille


class HostClock:
    def __init__(self, ticks_add, ticks_diff, start=0):
        self.ticks_add = ticks_add
        self.ticks_diff = ticks_diff
        self.now = start

    def ticks_ms(self):
        return self.now

    def advance(self, ms):
        self.now = self.ticks_add(self.now, ms)
