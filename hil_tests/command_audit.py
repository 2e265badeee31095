"""What each boat acted on, seen from inside the boat's own code: no command may run twice.

The station's side (acks, retries) cannot tell whether a boat acted on a
retried command again: a boat answers a repeat with the first result, so the
ACKs look the same either way. This watches the boat itself: it wraps each
host agent's ``Boat._on_command`` (the one place ``onboard/flotboat/boat.py``
acts on a COMMAND_INT, reached only for a command that is not a repeat of
the last id) and notes every call with the world's time::

    audit = CommandAudit(world)          # before the first step that may carry a command
    ...  world.step() ... audit.attach() # again after a boat is switched back on (a new Boat)
    audit.acted[2]                       # [(t_s, command_id, mav_cmd, result, boot), ...] of system 2
    audit.twice()                        # {system id: [(command_id, mav_cmd), ...] acted on again}

Only host agents (the boat code in this process) can be watched; other kinds
are refused with one line. A boat that reboots forgets its last id and may
act on a late retry once more, as the protocol wants: :meth:`twice` counts
per boot.
"""

from __future__ import annotations

from ground_station.errors import FlotillaError

GO = 17                      # MAV_CMD_NAV_LOITER_UNLIM: a go command


class AuditError(FlotillaError):
    exit_status = 2


class CommandAudit:
    def __init__(self, world):
        self.world = world
        self.acted = {b.system_id: [] for b in world.boats}   # per boat, every boot
        self._boots = {b.system_id: 0 for b in world.boats}
        self._watched = {}                                    # system id -> the Boat watched
        kinds = set(getattr(world, "kinds", ()))
        if kinds - {"host"}:
            raise AuditError(f"command audit: watches host agents only (the boat code in this "
                             f"process), not {', '.join(sorted(kinds - {'host'}))}")
        self.attach()

    def attach(self):
        """Watch every boat's current code (call again after a boat was switched back on)."""
        for b, agent in zip(self.world.boats, self.world.agents):
            boat = getattr(agent, "boat", None)
            sid = b.system_id
            if boat is None or self._watched.get(sid) is boat:
                continue
            if sid in self._watched:
                self._boots[sid] += 1
            self._watched[sid] = boat
            boat._on_command = self._spy(sid, boat._on_command)

    def _spy(self, sid, act):
        clock, log, boots = self.world.clock, self.acted[sid], self._boots

        def on_command(m):
            result = act(m)
            z = m["z"]
            cid = int(z) if 1.0 <= z <= 65535 and z == int(z) else 0
            log.append((clock.now_us / 1e6, cid, int(m["command"]), int(result), boots[sid]))
            return result
        return on_command

    def twice(self):
        """{system id: [(command_id, mav_cmd), ...]} acted on more than once in one boot
        (commands without an id are acted on every time by design and are left out)."""
        out = {}
        for sid, log in self.acted.items():
            seen, again = set(), []
            for _t, cid, cmd, _res, boot in log:
                key = (boot, cid, cmd)
                if cid and key in seen:
                    again.append((cid, cmd))
                seen.add(key)
            if again:
                out[sid] = again
        return out

    def gos(self, sid):
        """Times of the go commands system ``sid`` acted on."""
        return [t for t, _cid, cmd, _res, _boot in self.acted[sid] if cmd == GO]
