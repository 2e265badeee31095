"""The e-stop latch kept across resets: a file on the board's own filesystem.

The boat reads it once at boot (``latched()``) and stores it only when the
latch changes (``store(on)``: e-stop or disarm sets it, the station's resume
clears it), so the flash sees one write per e-stop.  The file's existence is
the latch: a file left empty by a power cut in the middle of the write still
reads as e-stopped (the safe side).  Only ``os`` and ``open`` are used, so it
runs on every port (boards, unix) and under CPython.
"""

import os


class FileLatch:
    def __init__(self, path):
        self.path = path

    def latched(self):
        try:
            os.stat(self.path)
        except OSError:
            return False
        return True

    def store(self, on):
        if on:
            with open(self.path, "wb") as f:
                f.write(b"e-stopped: cleared only by the station's resume\n")
        else:
            try:
                os.remove(self.path)
            except OSError:
                pass
