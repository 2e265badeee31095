"""mcap's Writer with its chunk indexes kept on disk instead of on the heap.

The ``mcap`` package's :class:`mcap.writer.Writer` keeps one
:class:`~mcap.records.ChunkIndex` (a Python object holding a dict of message
index offsets, one per channel) for every chunk of the file, for the whole
file, so that :meth:`finish` can write them into the summary. That suits a
file of a few large chunks; the recorder closes a chunk every 50 ms (so a
killed daemon's file reads to within 100 ms of the kill), up to 72,000
chunks an hour: in ``bench/daemon_soak.py`` (36,000 chunks in the hour) the
list grew the process by 24.7 MiB, for what is 3.9 MiB as summary bytes.

:class:`SpillingWriter` is the library's writer with two changes, nothing
else: each chunk index is serialised, as the exact bytes the summary will
hold, into an unnamed temporary file beside the record as its chunk closes
(:class:`_SpilledChunkIndexes` takes the place of the list); and
:meth:`finish` streams the summary to the output, copying the spilled chunk
index group in blocks, instead of building it in memory. The file is byte
for byte the one the library's writer makes from the same calls (schemas,
channels, statistics, chunk indexes, attachment and metadata indexes,
summary offsets, footer CRC), so mcap's readers, Foxglove and ``flotilla
report`` see no difference. The temporary file has no name on Linux
(``O_TMPFILE``) and disappears with the process, killed or not; an
unfinished record is finished by ``flotilla recover``, which rebuilds the
index from the chunks.

It reaches the Writer's private (name-mangled) attributes, the same in
every mcap release from 1.0 to 1.6; a release that renames them fails at
construction with a message naming this module, not in a file.
"""

from __future__ import annotations

import struct
import tempfile
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import DataEnd, Footer, SummaryOffset
from mcap.writer import MCAP0_MAGIC, IndexType, Writer

_COPY_BYTES = 1 << 20                 # block size of the chunk-index copy at finish (bytes)

# the Writer's private attributes this module reads or replaces
_PRIVATE = ("stream", "record_builder", "chunk_indices", "schemas", "channels", "statistics",
            "attachment_indexes", "metadata_indexes", "summary_offsets", "index_types",
            "repeat_schemas", "repeat_channels", "use_statistics", "use_summary_offsets",
            "enable_crcs", "data_section_crc", "should_close", "finalize_chunk", "flush")


class _SpilledChunkIndexes:
    """Stands in for the Writer's list of chunk indexes: :meth:`append` writes each as
    its summary record to ``fh`` and keeps only their count."""

    def __init__(self, fh):
        self.fh = fh
        self.count = 0
        self._builder = RecordBuilder()

    def append(self, index):
        index.write(self._builder)
        data = self._builder.end()
        self.fh.write(data)
        self.count += 1

    def __len__(self):
        return self.count

    def __iter__(self):
        raise TypeError("the chunk indexes are on disk; SpillingWriter.finish copies them")

    def blocks(self):
        """The spilled records, in order, in blocks of at most ``_COPY_BYTES``."""
        fh = self.fh
        fh.flush()
        fh.seek(0)
        while True:
            data = fh.read(_COPY_BYTES)
            if not data:
                break
            yield data
        fh.seek(0, 2)


class SpillingWriter(Writer):
    """:class:`mcap.writer.Writer` (same arguments) whose chunk indexes wait in a
    temporary file in ``index_dir`` (default: the system's temporary directory; give
    the record's own directory, so a tmpfs /tmp does not turn them back into memory)."""

    def __init__(self, output, *args, index_dir=None, **kwargs):
        super().__init__(output, *args, **kwargs)
        missing = [n for n in _PRIVATE if not hasattr(self, "_Writer__" + n)]
        if missing:
            from mcap.writer import __version__ as mcap_version
            raise RuntimeError(f"ground_station/mcap_writer.py: mcap {mcap_version}'s Writer has no "
                               f"{', '.join(missing)}; the spilling writer needs updating")
        self._spill = _SpilledChunkIndexes(
            tempfile.TemporaryFile(prefix=".mcap-chunk-index-", dir=index_dir))
        self._Writer__chunk_indices = self._spill

    def finish(self):
        """The library's finish, with the summary written as it is made (its CRC
        computed on the way) and the chunk index group copied from the spill file."""
        self._Writer__finalize_chunk()
        DataEnd(self._Writer__data_section_crc).write(self._Writer__record_builder)
        self._Writer__flush()

        stream = self._Writer__stream
        summary_start = stream.tell()
        offsets = self._Writer__summary_offsets
        written = 0
        crc = 0

        def emit(data):
            nonlocal written, crc
            stream.write(data)
            written += len(data)
            crc = zlib.crc32(data, crc)

        def group(opcode, records=None, blocks=None):
            start = written
            if records is not None:
                builder = RecordBuilder()
                for rec in records:
                    rec.write(builder)
                emit(builder.end())
            for data in blocks or ():
                emit(data)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=written - start))

        index_types = self._Writer__index_types
        if self._Writer__repeat_schemas:
            group(Opcode.SCHEMA, self._Writer__schemas.values())
        if self._Writer__repeat_channels:
            group(Opcode.CHANNEL, self._Writer__channels.values())
        if self._Writer__use_statistics:
            group(Opcode.STATISTICS, [self._Writer__statistics])
        if index_types & IndexType.CHUNK:
            group(Opcode.CHUNK_INDEX, blocks=self._spill.blocks())
        if index_types & IndexType.ATTACHMENT:
            group(Opcode.ATTACHMENT_INDEX, self._Writer__attachment_indexes)
        if index_types & IndexType.METADATA:
            group(Opcode.METADATA_INDEX, self._Writer__metadata_indexes)

        use_offsets = self._Writer__use_summary_offsets
        summary_offset_start = summary_start + written if use_offsets else 0
        if use_offsets:
            builder = RecordBuilder()
            for offset in offsets:
                offset.write(builder)
            emit(builder.end())

        summary_crc = 0
        if self._Writer__enable_crcs:
            summary_crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                                 0 if written == 0 else summary_start,
                                                 summary_offset_start), crc)
        Footer(summary_start=0 if written == 0 else summary_start,
               summary_offset_start=summary_offset_start,
               summary_crc=summary_crc).write(self._Writer__record_builder)
        self._Writer__flush()
        stream.write(MCAP0_MAGIC)
        self._spill.fh.close()
        if self._Writer__should_close:
            stream.close()
