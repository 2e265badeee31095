"""Fakes for the daemon's station on a test-driven clock: the clock, a serial port that keeps
what is written, and a mocap source whose frames the test puts in."""

from drivers.mocap.base import Frame, Pose


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def monotonic(self):
        return self.t

    @property
    def now_us(self):
        return int(round(self.t * 1e6))


class FakeSerial:
    in_waiting = 0

    def __init__(self):
        self.out = bytearray()

    def read(self, n):
        return b""

    def write(self, data):
        self.out += data
        return len(data)


class Frames:
    """A mocap source whose frames are put in by the test."""

    def __init__(self, mission):
        self.bodies = [b.rigid_body_id for b in mission.boats]
        self.waiting = []
        self.n = 0

    def add(self, t_s):
        self.n += 1
        self.waiting.append(Frame(self.n, t_s, {b: Pose(1.0 + b, 1.0, 0.0, t_s, True)
                                                for b in self.bodies}))

    def poll(self, timeout_s=0.0):
        return self.waiting.pop(0) if self.waiting else None
