"""A recorded run, read once: its entries by topic, its configuration, its mission.

:func:`load_run` reads an MCAP written by ``flotilla run`` (finished, or cut
short by a kill: :func:`ground_station.recorder.read_mcap` stops at the last
whole record) and checks that it is one: an MCAP file, with daemon records.
Errors are one line naming the file (:class:`RunFileError`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FlotillaError

MAGIC = b"\x89MCAP0\r\n"


class RunFileError(FlotillaError):
    """A file that is not a readable daemon recording (exit 2: the input is wrong)."""

    exit_status = 2


@dataclass
class Run:
    """One recorded run: ``path``, ``entries`` ``[(topic, t_us, msg)]`` in record order,
    ``topics`` {topic: [(t_us, msg)]}, ``metadata`` {name: {key: value}}, ``config``
    (the ``/daemon/config`` message, or None for a recording made before it existed),
    ``finished`` (the file has its MCAP footer: the writer closed it), ``last_us`` the
    latest record time in the file (the end of what a cut file holds), µs."""

    path: Path
    entries: list
    topics: dict
    metadata: dict
    config: dict | None
    finished: bool
    last_us: int = 0
    _mission: object = field(default=None, repr=False)

    def topic(self, name):
        return self.topics.get(name, [])

    @property
    def seed(self):
        if self.config is not None and self.config.get("seed") is not None:
            return int(self.config["seed"])
        s = self.metadata.get("flotilla", {}).get("seed")
        return None if s is None else int(s)

    def mission(self):
        """The run's mission: from the text recorded in ``/daemon/config`` (the file as it was
        when the run started), else from the file the metadata names."""
        if self._mission is None:
            from ..mission.loader import load_mission

            cfg = self.config or {}
            text = cfg.get("mission_text")
            src = self.metadata.get("flotilla", {}).get("mission")
            if text is None and src is None:
                raise RunFileError(f"{self.path}: names no mission (no /daemon/config, no metadata)")
            if text is None and not Path(src).is_file():
                raise RunFileError(f"{self.path}: recorded no mission text and its mission {src} "
                                   "is not there")
            src = src or f"{self.path} (/daemon/config)"
            self._mission = load_mission(src, text=text)
        return self._mission


# topics a report and a replay never read: not decoded (a third of a HIL record's messages)
UNREAD = frozenset(("/uart", "/boat/motors", "/truth/pose"))


def read_run_file(path):
    """One pass over an MCAP (finished or cut short): ``(entries, metadata, last_us,
    finished)``: the entries ``[(topic, t_us, msg)]`` in record order without the
    :data:`UNREAD` topics and the Foxglove views, every metadata record, the latest log
    time of any message (µs) and whether the file ends with its footer (closed)."""
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    entries, meta, last, finished = [], {}, 0, False
    schemas, channels = {}, {}
    loads = json.loads
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Message):
                    t_us = rec.log_time // 1000
                    if t_us > last:
                        last = t_us
                    topic = channels[rec.channel_id]
                    if topic is not None:
                        msg = loads(rec.data)
                        msg.pop("t_s", None)
                        entries.append((topic, t_us, msg))
                elif isinstance(rec, Channel):
                    schema = schemas.get(rec.schema_id, "")
                    keep = rec.topic not in UNREAD and not schema.startswith("foxglove.")
                    channels[rec.id] = rec.topic if keep else None
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Metadata):
                    meta.setdefault(rec.name, {}).update(rec.metadata)
                elif isinstance(rec, Footer):
                    finished = True
        except (McapError, struct.error, EOFError, ValueError, KeyError):
            pass                              # a file cut short ends at its last whole record
    return entries, meta, last, finished


def load_run(path):
    """Read ``path`` (an MCAP of ``flotilla run``) into a :class:`Run`; one-line errors."""
    p = Path(path)
    if not p.is_file():
        raise RunFileError(f"{p}: no such file")
    with open(p, "rb") as fh:
        head = fh.read(len(MAGIC))
    if head != MAGIC:
        raise RunFileError(f"{p}: not an MCAP file (no MCAP magic at its start)")
    entries, meta, last_us, finished = read_run_file(p)
    topics = {}
    for tp, t, m in entries:
        topics.setdefault(tp, []).append((t, m))
    if not any(tp.startswith("/daemon/") for tp in topics):
        raise RunFileError(f"{p}: no daemon records ({len(entries)} messages read, none on "
                           "/daemon/*): not a recording of flotilla run")
    cfg = topics.get("/daemon/config")
    return Run(p, entries, topics, meta, cfg[0][1] if cfg else None, finished, last_us=last_us)


def run_from_record(record, path="(in memory)", metadata=None):
    """A :class:`Run` of an in-memory :class:`~ground_station.recorder.Record` (a lockstep
    run in a test, a dashboard watching a run being made): the same reading as a file's."""
    entries = list(record.entries)
    topics = {}
    for tp, t, m in entries:
        topics.setdefault(tp, []).append((t, m))
    cfg = topics.get("/daemon/config")
    return Run(Path(path), entries, topics, dict(metadata or {}), cfg[0][1] if cfg else None, True,
               last_us=max((t for _tp, t, _m in entries), default=0))


def seed_entropy(config):
    """The recorded seed entropy (an int or a list of ints), or None."""
    e = (config or {}).get("seed_entropy")
    return None if e is None else json.loads(e)
