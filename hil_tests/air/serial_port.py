"""A pyserial-like endpoint on a lockstep module's host lines, for code written against pyserial.

``write(b)`` puts bytes on the host's TX at the air's current time; ``read(n)``
never blocks and returns what has arrived by that time (at most ``n``
bytes); ``in_waiting`` counts it. Time moves only when the world calls
``air.advance``.
"""

from __future__ import annotations


class LockstepSerial:
    def __init__(self, module):
        self._m = module
        self._buf = bytearray()
        self.port = f"lockstep:{module.name}"
        self.baudrate = module.host_baud
        self.timeout = 0
        self.is_open = True

    def _pull(self):
        self._buf += self._m.host_read(self._m.air.now_us)

    @property
    def in_waiting(self) -> int:
        self._pull()
        return len(self._buf)

    def read(self, size: int = 1) -> bytes:
        self._pull()
        out = bytes(self._buf[:size])
        del self._buf[:size]
        return out

    def write(self, data) -> int:
        if not self.is_open:
            raise OSError(f"{self.port}: write on a closed port")
        data = bytes(data)
        self._m.host_write(self._m.air.now_us, data)
        return len(data)

    def reset_input_buffer(self):
        self._pull()
        self._buf.clear()

    def flush(self):
        pass

    def close(self):
        self.is_open = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
