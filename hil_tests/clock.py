"""The one simulated clock of the lockstep harness.

Time is an integer count of microseconds, so that a seed replays to the bit
(no float accumulation drift between runs or machines). Everything in the
lockstep world reads this clock: physics, the virtual mocap, the air, the
boat agents (their own tick counters advance by the same steps) and the
ground-station components, which take ``clock.monotonic`` (seconds) where
they would take ``time.monotonic`` on the wall clock.

Like ArduPilot SITL's lockstep backend, nothing here waits: the world moves
only when ``advance`` is called.
"""

US_PER_S = 1_000_000


class SimClock:
    """Simulated time, microseconds since the world started."""

    def __init__(self, start_us=0):
        if int(start_us) != start_us or start_us < 0:
            raise ValueError(f"SimClock start_us: {start_us!r} is not a whole number >= 0")
        self.now_us = int(start_us)

    def advance(self, dt_us):
        if int(dt_us) != dt_us or dt_us <= 0:
            raise ValueError(f"SimClock.advance: {dt_us!r} us is not a whole number > 0")
        self.now_us += int(dt_us)
        return self.now_us

    def monotonic(self):
        """Seconds, for components written against ``time.monotonic``."""
        return self.now_us / US_PER_S

    time = monotonic

    def __repr__(self):
        return f"SimClock({self.now_us} us)"
