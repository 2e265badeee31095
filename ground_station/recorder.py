"""The record of a run (HIL or tank): every pose, byte, frame, motor output, decision and event.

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

The daemon adds its ``/daemon/*`` topics (docs/daemon.md, "Recording"),
among them ``/daemon/operator`` (:mod:`ground_station.daemon.operator`).

:class:`StreamingRecord` is a Record that also goes to disk as it is made, in
MCAP chunks closed every 50 ms of the record's clock (a killed process loses
at most the last 100 ms); :func:`read_mcap` reads finished and unfinished
files alike, :func:`recover_mcap` finishes an unfinished one. The MCAP also
carries the poses in Foxglove's schemas (:mod:`ground_station.foxglove_poses`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct

from . import foxglove_poses as _fox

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


    def poll(self, t_us):
        """The loop's clock reached ``t_us`` (µs): nothing to do in memory
        (:class:`StreamingRecord` closes a chunk when one is due)."""

    def write_mcap(self, path, metadata=None, names=None):
        """Write the record as an MCAP file; returns the path."""
        with open(path, "wb") as fh:
            sink = McapSink(fh, names=names)
            sink.write(self.entries)
            if metadata:
                sink.metadata(metadata)
            sink.finish()
        return path


def _index_dir(fh):
    """The directory of an open file's path (None: a stream with no file name)."""
    name = getattr(fh, "name", None)
    return os.path.dirname(os.path.abspath(name)) if isinstance(name, str) else None


FLUSH_EVERY_S = 0.05          # a chunk closed at least this often (record clock), < the 100 ms promise
# a hardware run's record: a loaded machine delays its passes too (measured, a SIGKILL's
# gap reached 90 ms at 50 ms under load 13); 25 ms chunks cost +0.1 % of a core there and
# an 18 % larger file (the tank record)
HARDWARE_FLUSH_EVERY_S = 0.025


# JSON of one entry: keys in the recording code's order (a fixed order: the digest hashes the
# entries, not this text); entries hold no cycles (check_circular off: a fifth less time)
_ENCODE = json.JSONEncoder(check_circular=False).encode


class McapSink:
    """Record entries to an MCAP stream: JSON messages, one JSON schema per topic
    (``flotilla.<topic with dots>``), plus Foxglove pose messages
    (:mod:`ground_station.foxglove_poses`) beside each pose. ``names``: boat system
    id -> name for the Foxglove frames (default ``boat<id>``).

    The chunk indexes wait on disk until :meth:`finish` (:mod:`ground_station.mcap_writer`:
    the library keeps one Python object per chunk, and a record closes 20 a second), in
    ``index_dir``: by default the directory of ``fh``'s file (the system's temporary
    directory for a stream without a file name)."""

    def __init__(self, fh, names=None, index_dir=None):
        from mcap.writer import CompressionType

        from .mcap_writer import SpillingWriter

        self._w = SpillingWriter(fh, chunk_size=1 << 30, compression=CompressionType.ZSTD,
                                 index_dir=_index_dir(fh) if index_dir is None else index_dir)
        self._w.start(profile="", library=f"flotilla/{SCHEMA_VERSION}")
        self._channels = {}
        self._names = dict(names or {})
        self._view = _fox.FoxgloveView(self._name)

    def _name(self, system_id):
        name = self._names.get(system_id)
        if name is None:
            name = self._names[system_id] = f"boat{system_id}"
        return name

    def _channel(self, topic, schema_name=None):
        w = self._w
        if schema_name is None:
            schema = w.register_schema(name="flotilla" + topic.replace("/", "."), encoding="jsonschema",
                                       data=b'{"type": "object"}')
        else:
            schema = w.register_schema(name=schema_name, encoding="jsonschema",
                                       data=_fox.SCHEMA_BYTES[schema_name])
        ch = self._channels[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                        schema_id=schema)
        return ch

    def _derived(self, messages):
        add, channels = self._w.add_message, self._channels
        for topic, schema, data, t_us in messages:
            ch = channels.get(topic)
            if ch is None:
                ch = self._channel(topic, schema)
            add(channel_id=ch, log_time=t_us * 1000, data=data, publish_time=t_us * 1000)

    def write(self, entries):
        add, channels, encode = self._w.add_message, self._channels, _ENCODE
        view, pose_topics = self._view, _fox.POSE_TOPICS
        for topic, t_us, msg in entries:
            ch = channels.get(topic)
            if ch is None:
                ch = self._channel(topic)
            ns = t_us * 1000
            add(channel_id=ch, log_time=ns, data=encode({"t_s": t_us / 1e6, **msg}).encode(),
                publish_time=ns)
            if topic in pose_topics or view._truth:
                self._derived(view.entry(topic, t_us, msg))
        self._derived(view.flush())

    def metadata(self, metadata, name="flotilla"):
        self._w.add_metadata(name, {k: str(v) for k, v in metadata.items()})

    def flush(self):
        """Close the chunk in progress and hand everything to the OS (no fsync)."""
        self._w.flush()

    def finish(self):
        self._w.finish()


class StreamingRecord(Record):
    """A :class:`Record` that goes to disk as it is made.

    Entries are kept in memory as in a plain Record (``keep=True``: the digest,
    ``topic()`` and the HIL's checks work unchanged) and written to the MCAP at
    ``path`` in chunks: whenever an entry's time (or :meth:`poll`'s) is
    ``flush_every_s`` past the last flush, the entries not written yet become one
    closed chunk and the file is flushed to the OS. A process killed at record
    time T (SIGKILL, a crash) leaves a file holding every entry made before
    T - ``flush_every_s`` - one loop pass; :func:`read_mcap` reads such an
    unfinished file, :func:`recover_mcap` (``flotilla recover``) rewrites it as
    a finished, indexed one. ``fsync=True`` also forces each chunk to the disk
    (a power cut then loses at most the same; without it the OS holds it).

    ``keep=False`` (long tank runs): entries are hashed into the digest and
    dropped once written, so memory stays bounded; ``digest()`` still covers
    every entry, ``topic()`` sees only the ones not written yet.

    ``flush_on_add=False``: only :meth:`poll` flushes (the hardware daemon
    polls at the end of every pass, so a chunk's encoding and compression,
    about 1 ms, never falls between a mocap frame and its pose relay); the
    promise is the same, T - ``flush_every_s`` - one pass.
    """

    def __init__(self, path, metadata=None, names=None, flush_every_s=FLUSH_EVERY_S, keep=True,
                 fsync=False, flush_on_add=True):
        super().__init__()
        self.path = path
        self._fh = open(path, "wb")
        self._sink = McapSink(self._fh, names=names)
        if metadata:
            self._sink.metadata(metadata)
        self._period_us = int(round(flush_every_s * 1e6))
        self._next_us = self._period_us
        self._written = 0
        self._keep = bool(keep)
        self._fsync = bool(fsync)
        self._flush_on_add = bool(flush_on_add)
        self.chunks = 0
        self.closed = False

    def add(self, topic, t_us, **fields):
        Record.add(self, topic, t_us, **fields)
        if self._flush_on_add and t_us >= self._next_us:
            self.flush(t_us)

    def poll(self, t_us):
        if t_us >= self._next_us:
            self.flush(t_us)

    def flush(self, t_us=None):
        """Write the entries not written yet as one chunk and flush the file."""
        if self.closed:
            return
        entries = self.entries
        if self._written < len(entries):
            self._sink.write(entries[self._written:])
            self._written = len(entries)
            self._sink.flush()
            self.chunks += 1
            if self._fsync:
                os.fsync(self._fh.fileno())
            if not self._keep:
                self.digest()                 # hash them, then let them go
                del entries[:]
                self._hashed = self._written = 0
        if t_us is not None:
            self._next_us = int(t_us) + self._period_us

    def add_metadata(self, metadata, name="flotilla"):
        self.flush()
        self._sink.metadata(metadata, name)

    def close(self, metadata=None):
        """Write what is left, the metadata, the summary and the index; close the file."""
        if self.closed:
            return self.path
        self.flush()
        if metadata:
            self._sink.metadata(metadata)
        self._sink.finish()
        self._fh.close()
        self.closed = True
        return self.path

    def write_mcap(self, path, metadata=None, names=None):
        if os.path.abspath(path) == os.path.abspath(self.path):
            return self.close(metadata)
        if not self._keep:
            raise ValueError("write_mcap: this record keeps nothing in memory (keep=False); "
                             f"it is in {self.path}")
        return super().write_mcap(path, metadata, names)

    def __del__(self):
        fh = getattr(self, "_fh", None)
        if fh is not None and not self.closed:
            try:
                self.flush()
            except Exception:
                pass


def iter_mcap(path, derived=False):
    """``(topic, schema name, log_time_ns, data bytes)`` of every message of an MCAP file in
    file order, finished or not: a file whose writer was killed is read up to its last whole
    record (mcap's ``StreamReader``; the truncated tail is ignored). ``derived``: also the
    Foxglove pose messages."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels = {}, {}
    with open(path, "rb") as fh:
        records = StreamReader(fh, skip_magic=False).records
        try:
            for rec in records:
                if isinstance(rec, Message):
                    topic, schema = channels[rec.channel_id]
                    if derived or not schema.startswith("foxglove."):
                        yield topic, schema, rec.log_time, rec.data
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
        except (McapError, struct.error, EOFError, ValueError):
            return                            # an unfinished file ends here


def read_mcap(path):
    """``[(topic, t_us, msg)]`` from an MCAP written by :meth:`Record.write_mcap` or a
    :class:`StreamingRecord` (finished or not), in the order they were recorded (a boat's
    bytes are stamped where in the step its loop ran, so the record is not strictly sorted
    by time). The Foxglove pose messages are left out: they repeat ``/mocap/pose``."""
    out = []
    for topic, _schema, log_ns, data in iter_mcap(path):
        msg = json.loads(data)
        msg.pop("t_s", None)
        out.append((topic, log_ns // 1000, msg))
    return out


def read_metadata(path):
    """``{name: {key: value}}`` of the metadata records of an MCAP file (finished or not)."""
    from mcap.exceptions import McapError
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out = {}
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Metadata):
                    out.setdefault(rec.name, {}).update(rec.metadata)
        except (McapError, struct.error, EOFError, ValueError):
            pass
    return out


def recover_mcap(src, dst):
    """Rewrite the readable part of a (possibly unfinished) MCAP ``src`` as a finished,
    indexed file ``dst``; returns ``(messages, last log time in µs or None)``."""
    from mcap.writer import CompressionType

    from .mcap_writer import SpillingWriter

    n, last = 0, None
    meta = read_metadata(src)
    with open(dst, "wb") as fh:
        w = SpillingWriter(fh, compression=CompressionType.ZSTD, index_dir=_index_dir(fh))
        w.start(profile="", library=f"flotilla/{SCHEMA_VERSION} recovered")
        channels = {}
        for topic, schema, log_ns, data in iter_mcap(src, derived=True):
            ch = channels.get(topic)
            if ch is None:
                sid = w.register_schema(
                    name=schema, encoding="jsonschema",
                    data=_fox.SCHEMA_BYTES.get(schema, b'{"type": "object"}'))
                ch = channels[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                          schema_id=sid)
            w.add_message(channel_id=ch, log_time=log_ns, data=data, publish_time=log_ns)
            n += 1
            last = log_ns // 1000 if last is None else max(last, log_ns // 1000)
        for name, values in meta.items():
            w.add_metadata(name, values)
        w.finish()
    return n, last
