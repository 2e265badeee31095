"""The station's own XBee: its settings read at the start, read again whenever its port comes back.

A USB radio that is unplugged and plugged back (or swapped for a spare) may
come back with other settings: another channel (CH) or PAN id (ID), and the
boats cannot hear it; another API mode (AP), and the frames are misread; or
it does not answer at all (transparent mode AP=0, another baud rate BD).
Without a check the only sign is every boat going silent. So:

* at the start the radio bridge asks SH (the readiness check: the module
  answers) and, with :attr:`ModuleCheck.settings`, AP, CH and ID; those
  answers are the reference (the fleet was heard with them);
* when the port comes back (the link's ``on_reconnect``) it asks them again,
  every ``RETRY_S`` until every answer is in;
* other values than the reference are a problem line naming each setting
  and both values (as soon as one answer differs: a module in API mode 1
  garbles what an API mode 2 host reads of some answers); no answer for ``SILENT_S`` is a problem line too (the
  queries go on, once a second). A later check that matches clears it.

While :attr:`ModuleCheck.problem` is set the radio bridge is not ready (its
readiness says so on the bus, and the allocation issues no switch). Pure
bookkeeping on the caller's clock: the bridge writes the queries and feeds
the answers.
"""

from __future__ import annotations

SETTINGS = ("AP", "CH", "ID")
NAMES = {"AP": "API mode", "CH": "channel", "ID": "PAN id"}
# AT frame id per command, chosen so that no byte of a query needs escaping (a module in
# API mode 1 reads them too, and its AP answer says so)
FRAME_IDS = {"SH": 0x52, "AP": 0x54, "CH": 0x55, "ID": 0x56, "SL": 0x57}
RETRY_S = 0.25              # a re-check's unanswered queries are sent again after this, s
SILENT_S = 2.0              # no full answer this long after the port came back: a problem, s
SLOW_RETRY_S = 1.0          # then the queries go on this often, s


def _show(cmd, value):
    return str(value) if cmd == "AP" else f"0x{value:X}"


class ModuleCheck:
    """See the module docstring. ``api_mode``: the mission's ``radio.api_mode`` (for the
    problem line); ``settings``: also read AP, CH and ID at the start.

    ``expect``: what the mission says this module is, checked against its first answers:
    ``{"channel": CH, "address": 64-bit address or None, "where": "radios[1]"}`` (given
    only for a ``radios:`` list, which states each radio's channel; a lone ``radio:``
    section does not, and then nothing is expected). A module on another channel than
    its boats, or another radio's module on this port, is then one problem line at the
    start instead of boats that are never heard."""

    def __init__(self, api_mode, settings=False, expect=None, label="station radio"):
        self.api_mode = int(api_mode)
        self.settings = bool(settings)
        self.expect = dict(expect or {})
        self.label = label
        self.reference = {}          # command -> value from the first answers
        self.first = {}              # SH, SL, CH as first answered (the mission's check)
        self.compared = not self._wanted()
        self.problem = None          # one line while the module is not as it was
        self._mission_problem = None  # the module is not the one the mission names (stays)
        self.rechecks = 0
        self._back = False
        self._check = None           # while re-checking: since_s, next_s, answers, told

    def _wanted(self):
        """The first answers the mission's expectation needs."""
        out = ()
        if self.expect.get("channel") is not None:
            out += ("CH",)
        if self.expect.get("address") is not None:
            out += ("SH", "SL")
        return out

    def first_queries(self):
        """The AT commands of the check at the start."""
        extra = tuple(k for k in self._wanted() if k not in ("SH",) and not (self.settings and k in SETTINGS))
        return ("SH",) + (SETTINGS if self.settings else ()) + extra

    def _against_mission(self):
        """None, or ``(event, line, changed)`` once the first answers are in."""
        if self.compared or not all(k in self.first for k in self._wanted()):
            return None
        self.compared = True
        changed, said = {}, []
        where = self.expect.get("where", "radios")
        ch = self.expect.get("channel")
        if ch is not None and self.first["CH"] != ch:
            changed["CH"] = (ch, self.first["CH"])
            said.append(f"its channel is CH 0x{self.first['CH']:X} ({self.first['CH']}), the mission's "
                        f"{where}.channel is {ch}: its boats are on {ch}")
        addr = self.expect.get("address")
        if addr is not None:
            got = (self.first["SH"] << 32) | self.first["SL"]
            if got != addr:
                changed["address"] = (addr, got)
                said.append(f"its address is {got:016X}, the mission's {where}.address is {addr:016X} "
                            "(another radio's module on this port?)")
        if not changed:
            return None
        self.problem = self._mission_problem = (
            f"{self.label}: the module is not the one the mission names: " + "; ".join(said)
            + " (flotilla radio probe shows a module's settings)")
        return "mismatch", self.problem, changed

    def port_back(self):
        """The port was reopened (the link's task calls this): check at the next pass."""
        self._back = True

    def on_answer(self, response):
        """An AT command response (:class:`drivers.xbee.frames.AtResponse`) from the module."""
        if not response.ok:
            return
        value = int.from_bytes(response.data, "big")
        if response.command in ("SH", "SL", "CH"):
            self.first.setdefault(response.command, value)
        if self._check is not None:
            self._check["answers"][response.command] = value
        elif response.command in SETTINGS:
            self.reference.setdefault(response.command, value)

    def step(self, now, ask):
        """One pass at ``now`` (s); ``ask(command)`` writes one AT query. Returns
        ``(event, line, changed)`` when the outcome changed (event ``"changed"``,
        ``"silent"`` or ``"ok"``; ``changed``: {command: (was, now)}), else None."""
        told = self._against_mission()
        if told is not None:
            return told
        if self._back:
            self._back = False
            self.rechecks += 1
            self._check = {"since_s": now, "next_s": now, "answers": {}, "told": False}
        c = self._check
        if c is None:
            return None
        want = ("SH",) + tuple(k for k in SETTINGS if self.settings or k in self.reference)
        got = c["answers"]
        changed = {k: (self.reference[k], got[k]) for k in SETTINGS
                   if k in got and k in self.reference and got[k] != self.reference[k]}
        if changed or all(k in got for k in want):          # one setting off is enough
            self._check = None
            for k in SETTINGS:
                if k in got:
                    self.reference.setdefault(k, got[k])
            if changed:
                self.problem = ("station radio: came back with other settings: "
                                + "; ".join(f"{NAMES[k]} {k} {_show(k, new)}, was {_show(k, old)}"
                                            for k, (old, new) in changed.items())
                                + ": the boats cannot hear it; set it back (flotilla radio probe "
                                  "shows its settings) and plug it in again")
                return "changed", self.problem, changed
            self.problem = self._mission_problem     # as it was: still not the mission's, if so
            same = ", ".join(f"{k} {_show(k, got[k])}" for k in SETTINGS if k in got)
            return "ok", f"station radio: answers again after its port came back ({same or 'SH'})", {}
        if now + 1e-9 >= c["next_s"]:
            for k in want:
                if k not in got:
                    ask(k)
            silent = now - c["since_s"] >= SILENT_S
            c["next_s"] = now + (SLOW_RETRY_S if silent else RETRY_S)
            if silent and not c["told"]:
                c["told"] = True
                self.problem = (f"station radio: no answer to AT commands {SILENT_S:g} s after its "
                                f"port came back: the module is not in API mode {self.api_mode} "
                                "(AP=0 transparent mode) or not at radio.baud; the boats are not "
                                "reached")
                return "silent", self.problem, {}
        return None
