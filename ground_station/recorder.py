"""The record of a HIL run: every pose, byte, frame, motor output and event.

A record is a time-ordered list of ``(topic, t_us, message)`` with
``message`` a flat dict of JSON values. ``digest()`` is a SHA-256 over a
canonical encoding of all of it, so "the same seed gives a bit-identical
record" is one comparison. ``write_mcap(path)`` stores it as MCAP (the
``mcap`` package) with JSON messages and a JSON schema per topic, the form
the daemon's recorder writes, so ``flotilla identify`` and later the report
and replay tools read HIL runs and tank runs alike.

Topics (times ``t_s`` in simulated seconds; log time is the same in ns):

==================  =========================================================
``/truth/pose``     physics state per boat every ``truth_every`` steps:
                    boat, x_m, y_m, yaw_rad, u_mps, v_mps, r_radps
``/mocap/frame``    what the motion capture delivered, one entry a frame:
                    frame, stamp_s, and per boat (lists in one order) boat,
                    x_m, y_m, yaw_rad, valid
``/boat/motors``    boat, left_us, right_us (pulse widths; None: no pulse),
                    left_permille, right_permille
``/boat/state``     boat, state, failsafe (when the agent reports them)
``/uart``           node, direction (``host_tx`` / ``host_rx``), data (hex)
``/station/rx``     MAVLink messages the station decoded: boat, type, fields
``/station/tx``     what the station sent: kind, target, seq
``/events``         fault starts and ends, contacts, errors: kind + details
==================  =========================================================
"""

from __future__ import annotations

import hashlib
import json
import math

SCHEMA_VERSION = 1


_PLAIN = {int, float, str, bool, type(None)}
_PLAIN_NOT_FLOAT = frozenset((int, str, bool, type(None)))
_DIGEST_CHUNK = 20_000         # entries hashed per joined string (bounded memory)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (bytes, bytearray)):
        return bytes(v).hex()
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict)):   # numpy scalar
        return _clean(v.item())
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


_NUMBER_TYPES = frozenset((int, float, bool))


def _plain_numbers(v):
    """A list of ints, floats and bools, all finite (sums of finite numbers can only
    overflow to inf, which sends a plain list to the slow path: still right)."""
    if not set(map(type, v)) <= _NUMBER_TYPES:
        return False
    s = sum(v)
    return not s - s


class Record:
    def __init__(self):
        self.entries = []                  # (topic, t_us, dict)
        self._hash = hashlib.sha256()
        self._hashed = 0                   # entries already in self._hash

    def add(self, topic, t_us, **fields):
        for v in fields.values():
            if type(v) is float:
                if v - v:                  # NaN or infinite (finite: 0.0)
                    break
            elif type(v) is list:          # a column: plain numbers, all finite
                if not _plain_numbers(v):
                    break
            elif type(v) not in _PLAIN_NOT_FLOAT:
                break
        else:
            self.entries.append((topic, int(t_us), fields))
            return
        self.entries.append((topic, int(t_us), {k: _clean(v) for k, v in fields.items()}))

    def digest(self):
        """SHA-256 over every entry in order: ``topic|t_us|repr(fields)\n`` each.

        Hashed when asked (entries not hashed yet), so a run that never asks pays
        nothing; the value is a function of the entries only, whenever it is asked.
        """
        entries = self.entries
        n = len(entries)
        # repr of plain values is exact (floats print their shortest round-trip
        # form) and keyword order is the caller's code: canonical for a digest
        for lo in range(self._hashed, n, _DIGEST_CHUNK):
            self._hash.update("".join([f"{tp}|{t}|{f!r}\n" for tp, t, f
                                       in entries[lo:min(n, lo + _DIGEST_CHUNK)]]).encode())
        self._hashed = max(self._hashed, n)
        return self._hash.hexdigest()

    def topic(self, name):
        """``[(t_us, msg)]`` of one topic, in time order."""
        return [(t, m) for tp, t, m in self.entries if tp == name]

    def events(self, kind=None):
        return [(t, m) for t, m in self.topic("/events") if kind is None or m.get("kind") == kind]

    def write_mcap(self, path, metadata=None):
        """Write the record as an MCAP file; returns the path."""
        from mcap.writer import Writer

        with open(path, "wb") as fh:
            w = Writer(fh)
            w.start(profile="", library=f"flotilla-hil/{SCHEMA_VERSION}")
            channels = {}
            for topic, t_us, msg in self.entries:
                if topic not in channels:
                    schema = w.register_schema(
                        name="flotilla" + topic.replace("/", "."), encoding="jsonschema",
                        data=json.dumps({"type": "object"}).encode())
                    channels[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                         schema_id=schema)
                data = json.dumps({"t_s": t_us / 1e6, **msg}, sort_keys=True).encode()
                w.add_message(channel_id=channels[topic], log_time=t_us * 1000, data=data,
                              publish_time=t_us * 1000)
            if metadata:
                w.add_metadata("flotilla", {k: str(v) for k, v in metadata.items()})
            w.finish()
        return path


def read_mcap(path):
    """``[(topic, t_us, msg)]`` from an MCAP written by :meth:`Record.write_mcap`, in the
    order they were recorded (a boat's bytes are stamped where in the step its loop
    ran, so the record is not strictly sorted by time)."""
    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            msg = json.loads(message.data)
            msg.pop("t_s", None)
            out.append((channel.topic, message.log_time // 1000, msg))
    return out
