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
    ``finished`` (the file has its MCAP summary: the writer closed it)."""

    path: Path
    entries: list
    topics: dict
    metadata: dict
    config: dict | None
    finished: bool
    _mission: object = field(default=None, repr=False)

    def topic(self, name):
        return self.topics.get(name, [])

    @property
    def last_us(self):
        """The latest record time in the file, µs (the end of what a cut file holds)."""
        return max((t for _tp, t, _m in self.entries), default=0)

    @property
    def seed(self):
        if self.config is not None and self.config.get("seed") is not None:
            return int(self.config["seed"])
        s = self.metadata.get("flotilla", {}).get("seed")
        return None if s is None else int(s)

    def mission(self):
        """The run's mission: from the text recorded in ``/daemon/config`` (the file as it was
        when the run started), else from the path the metadata names."""
        if self._mission is None:
            from ..mission.loader import load_mission

            cfg = self.config or {}
            text = cfg.get("mission_text")
            src = cfg.get("mission_path") or self.metadata.get("flotilla", {}).get("mission")
            if text is None and src is None:
                raise RunFileError(f"{self.path}: names no mission (no /daemon/config, no metadata)")
            if text is None and not Path(src).is_file():
                raise RunFileError(f"{self.path}: recorded no mission text and its mission {src} "
                                   "is not there")
            self._mission = load_mission(src, text=text)
        return self._mission


def load_run(path):
    """Read ``path`` (an MCAP of ``flotilla run``) into a :class:`Run`; one-line errors."""
    from ..recorder import read_mcap, read_metadata

    p = Path(path)
    if not p.is_file():
        raise RunFileError(f"{p}: no such file")
    with open(p, "rb") as fh:
        head = fh.read(len(MAGIC))
        fh.seek(0, 2)
        size = fh.tell()
        tail = b""
        if size >= 2 * len(MAGIC):
            fh.seek(size - len(MAGIC))
            tail = fh.read(len(MAGIC))
    if head != MAGIC:
        raise RunFileError(f"{p}: not an MCAP file (no MCAP magic at its start)")
    entries = read_mcap(p)
    topics = {}
    for tp, t, m in entries:
        topics.setdefault(tp, []).append((t, m))
    if not any(tp.startswith("/daemon/") for tp in topics):
        raise RunFileError(f"{p}: no daemon records ({len(entries)} messages, none on /daemon/*): "
                           "not a recording of flotilla run")
    cfg = topics.get("/daemon/config")
    return Run(p, entries, topics, read_metadata(p), cfg[0][1] if cfg else None, tail == MAGIC)


def run_from_record(record, path="(in memory)", metadata=None):
    """A :class:`Run` of an in-memory :class:`~ground_station.recorder.Record` (a lockstep
    run in a test, a dashboard watching a run being made): the same reading as a file's."""
    entries = list(record.entries)
    topics = {}
    for tp, t, m in entries:
        topics.setdefault(tp, []).append((t, m))
    cfg = topics.get("/daemon/config")
    return Run(Path(path), entries, topics, dict(metadata or {}), cfg[0][1] if cfg else None, True)


def seed_entropy(config):
    """The recorded seed entropy (an int or a list of ints), or None."""
    e = (config or {}).get("seed_entropy")
    return None if e is None else json.loads(e)
