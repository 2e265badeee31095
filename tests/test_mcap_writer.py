"""The recorder's MCAP writer keeps its chunk indexes on disk (ground_station/mcap_writer.py):
the file is the library writer's, byte for byte, and the recorder's memory does not grow
with the chunks it closes (20 a second)."""

import io
import os
import struct
import tracemalloc
import zlib

from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from ground_station.mcap_writer import SpillingWriter
from ground_station.recorder import StreamingRecord, iter_mcap, read_mcap


def _write(cls, index_types=IndexType.ALL, enable_crcs=True):
    out = io.BytesIO()
    w = cls(out, chunk_size=1 << 30, compression=CompressionType.ZSTD, index_types=index_types,
            enable_crcs=enable_crcs)
    w.start(profile="", library="test")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b'{"type": "object"}')
    chans = [w.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=sid)
             for i in range(3)]
    for i in range(400):
        w.add_message(channel_id=chans[i % 3 if i % 5 else 0], log_time=(400 - i) * 1000 if i % 11 == 0
                      else i * 1000, data=b'{"i": %d}' % i, publish_time=i * 1000)
        if i % 7 == 0:
            w.flush()
        if i == 200:
            w.add_metadata("m", {"k": "v"})
            w.add_attachment(1, 2, "a.txt", "text/plain", b"hello")
    w.finish()
    return out.getvalue()


def test_the_file_is_the_library_writers_byte_for_byte():
    """Schemas, channels, statistics, chunk indexes (copied from the spill file), attachment
    and metadata indexes, summary offsets and the footer's CRC: the same bytes."""
    for kw in ({}, {"enable_crcs": False}, {"index_types": IndexType.CHUNK | IndexType.METADATA}):
        want = _write(Writer, **kw)
        assert _write(SpillingWriter, **kw) == want, kw
    # and the summary CRC of that file is right (the Python reader does not check it)
    data = want
    summary_start, offset_start, crc = struct.unpack_from("<QQI", data, len(data) - 8 - 20)
    footer_head = data[len(data) - 8 - 29:len(data) - 8 - 4]
    assert footer_head[0] == 0x02 and summary_start > 0
    assert zlib.crc32(footer_head, zlib.crc32(data[summary_start:len(data) - 8 - 29])) == crc


def _chunks(rec, k0, k1):
    """50 ms of a daemon's record per k: counts, a boat's bytes, a rate update."""
    for k in range(k0, k1):
        t = k * 50_000
        rec.add("/daemon/counts", t, x=[k % 4, 4 - k % 4], team=4)
        rec.add("/uart", t + 7_000, node=f"boat{k % 5}", direction="host_tx", data=b"\x01\x02")
        if k % 3 == 0:
            rec.add("/daemon/rates", t + 9_000, rates_per_s=[0.01, 0.02], total_per_s=0.03)


def test_the_recorders_memory_does_not_grow_with_its_chunks(tmp_path):
    """2,000 chunks (100 s of record) after a warm-up retain less than 16 KiB in all
    (tracemalloc; about 1.3 KiB measured); mcap's own writer kept about 560 B a chunk
    here (three channels), 1.1 MB. The file
    is a valid indexed MCAP with every message and one chunk index per chunk."""
    path = tmp_path / "r.mcap"
    rec = StreamingRecord(str(path), keep=False)
    _chunks(rec, 0, 500)                  # channels registered, buffers at their size
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        _chunks(rec, 500, 2500)
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert rec.chunks >= 2499
    assert grown < 16 * 1024, f"{grown} B retained over 2,000 chunks"
    # the chunk indexes are in an unnamed file beside the record (not in /tmp, not left behind)
    spill = rec._sink._w._spill
    assert os.readlink(f"/proc/self/fd/{spill.fh.fileno()}").startswith(str(tmp_path))
    assert os.listdir(tmp_path) == ["r.mcap"]
    assert spill.count == rec.chunks
    rec.close()
    assert os.listdir(tmp_path) == ["r.mcap"]

    streamed = list(iter_mcap(str(path)))
    assert len(streamed) == 2 * 2500 + 834
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count == rec.chunks
        assert summary.statistics.message_count == len(streamed)
        assert {c.topic for c in summary.channels.values()} == {"/daemon/counts", "/uart", "/daemon/rates"}
        # read through the index (chunk indexes and message indexes), in log-time order
        indexed = [(ch.topic, m.log_time, m.data) for _s, ch, m in reader.iter_messages()]
        one = [(ch.topic, m.log_time, m.data)
               for _s, ch, m in reader.iter_messages(topics=["/uart"], starting_at=10**11,
                                                     ending_before=10**11 + 10**9)]
    assert indexed == sorted(((tp, t, d) for tp, _s, t, d in streamed), key=lambda e: e[1])
    assert len(one) == 20 and all(tp == "/uart" for tp, _t, _d in one)
    assert read_mcap(path)[:2] == [("/daemon/counts", 0, {"x": [0, 4], "team": 4}),
                                   ("/uart", 7_000, {"node": "boat0", "direction": "host_tx",
                                                     "data": "0102"})]
