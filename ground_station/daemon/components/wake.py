"""The alarm of a component's wall-clock loop: its next deadline or new data, whichever first.

A component process (:func:`~ground_station.daemon.components.process.run`)
steps every 10 ms, and also at once when something it relays arrives, so a
mocap frame is not left waiting for the next deadline at each process it
crosses:

* file descriptors (:meth:`Wake.watch_fd`): the NatNet client's sockets in
  the mocap bridge; the loop takes the datagram in the pass the socket wakes;
* bus subscribers (:meth:`Wake.watch`): the radio bridge's subscriber to
  ``mocap``; zenoh calls the subscriber's ``on_data`` on its own thread once
  the sample is queued, which writes a byte into a pipe the loop waits on
  (the self-pipe: one ``select`` for sockets and threads alike).

The pass such a wake-up runs does not use up a deadline: the timer passes
still fall every 10 ms. Nothing here exists in lockstep (the lockstep bus has
no threads and no ``on_data``); the component's ``step`` is the same code
either way.
"""

from __future__ import annotations

import os
import selectors


class Wake:
    def __init__(self):
        self._sel = selectors.DefaultSelector()
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self._sel.register(self._r, selectors.EVENT_READ)
        self.by_data = 0            # waits ended by data (passes woken)

    def watch_fd(self, fd):
        """Wake when ``fd`` turns readable (the reader must empty it in the pass)."""
        self._sel.register(fd, selectors.EVENT_READ)

    def watch(self, subscriber):
        """Wake when a message arrives on ``subscriber`` (a Zenoh bus subscriber)."""
        subscriber.on_data = self.ring

    def ring(self):
        """Data came (any thread): the loop's wait ends."""
        try:
            os.write(self._w, b"\x01")
        except BlockingIOError:
            pass                    # the pipe is full: a wake-up is waiting already

    def _drain_pipe(self):
        try:
            while os.read(self._r, 4096):
                pass
        except BlockingIOError:
            pass

    def wait(self, delay_s):
        """Wait at most ``delay_s`` seconds; True when data ended the wait first. A wait of
        zero or less returns False at once (the pass due now takes what is there)."""
        if delay_s <= 0:
            self._drain_pipe()
            return False
        events = self._sel.select(delay_s)
        if not events:
            return False
        self._drain_pipe()     # before the pass: a sample queued after this rings again
        self.by_data += 1
        return True

    def close(self):
        self._sel.close()
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass


__all__ = ["Wake"]
