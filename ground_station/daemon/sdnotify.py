"""systemd's readiness protocol (sd_notify(3)): newline-separated ``KEY=value`` lines in one
datagram to the unix socket ``$NOTIFY_SOCKET``; nothing at all when it is unset
(``flotilla run`` in a terminal).

Written here rather than taken from a library: the protocol is one ``sendto``
and the Python packages for it are either unmaintained since 2017
(``sdnotify``) or bind libsystemd through C (``systemd-python``,
``cysystemd``), which a venv on the tank's laptop would have to build.

What ``flotilla run`` sends (``config/flotilla.service`` is ``Type=notify``):
``STATUS=`` lines as the run goes (waiting for the fleet, links down and up,
the mission's progress), ``READY=1`` when the fleet is ready and the mission
has started, ``WATCHDOG=1`` from the stepping loop every half of
``$WATCHDOG_USEC`` when the unit sets ``WatchdogSec=``, ``STOPPING=1`` on a
stop.
"""

from __future__ import annotations

import os
import socket

from ..errors import FlotillaError


class NotifyError(FlotillaError):
    """$NOTIFY_SOCKET or $WATCHDOG_USEC is not what systemd sets."""

    exit_status = 2


class Notifier:
    """``notify("READY=1", "STATUS=...")``; a no-op without ``NOTIFY_SOCKET``.

    ``environ``: where to read ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and
    ``WATCHDOG_PID`` (default ``os.environ``). ``warn``: called once with one
    line if a datagram cannot be sent (the service manager went away).
    """

    def __init__(self, environ=None, warn=None):
        env = os.environ if environ is None else environ
        path = env.get("NOTIFY_SOCKET") or None
        if path is not None and path.startswith("@"):
            path = "\0" + path[1:]               # abstract namespace
        if path is not None and not path.startswith(("/", "\0")):
            raise NotifyError(f"NOTIFY_SOCKET={path!r}: not a unix socket path or @abstract name")
        self.address = path
        self.watchdog_s = None                     # how often to send WATCHDOG=1, seconds
        usec, pid = env.get("WATCHDOG_USEC"), env.get("WATCHDOG_PID")
        if path is not None and usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_s = int(usec) / 2e6
            except ValueError:
                raise NotifyError(f"WATCHDOG_USEC={usec!r}: not a whole number of microseconds") \
                    from None
        self._warn = warn
        self._warned = False
        self._sock = None
        self.sent = 0

    @property
    def enabled(self):
        return self.address is not None

    def notify(self, *lines):
        """Send ``lines`` (``"READY=1"``, ``"STATUS=..."``) as one datagram; True when sent."""
        if self.address is None:
            return False
        data = "\n".join(line.replace("\n", " ") for line in lines).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(data, self.address)
        except OSError as err:
            if not self._warned and self._warn is not None:
                self._warn(f"sd_notify: cannot send to NOTIFY_SOCKET ({err.strerror or err})")
            self._warned = True
            return False
        self.sent += 1
        return True

    def status(self, text):
        return self.notify(f"STATUS={text}")

    def ready(self, text):
        return self.notify("READY=1", f"STATUS={text}")

    def watchdog(self):
        return self.notify("WATCHDOG=1")

    def stopping(self, text):
        return self.notify("STOPPING=1", f"STATUS={text}")

    def close(self):
        if self._sock is not None:
            self._sock.close()
            self._sock = None
