"""A lean MCAP writer for the recorder's hot path (MCAP spec v0, the records rosbag2 files use).

Why not ``mcap.writer.Writer``: it costs ~10 us per message (a dataclass and a record builder per
message) and has no public way to close the open chunk, which the recorder needs every second for
crash safety. This writer packs a message record with one ``struct`` call into the open chunk
(~2 us) and has ``flush_chunk()``. Everything it writes is checked by the ``mcap`` library's reader,
``rosbags`` and ``mcap_ros2`` in the tests: chunks with message indexes, chunk/metadata indexes,
repeated schemas and channels, a Statistics record, summary offsets, the data section CRC and the
summary CRC.
"""

from __future__ import annotations

import struct
import zlib

try:
    import zstandard
except ImportError:  # pragma: no cover - pinned in requirements.txt
    zstandard = None
try:
    import lz4.frame as lz4frame
except ImportError:
    lz4frame = None

MAGIC = b'\x89MCAP0\r\n'
_MSG = struct.Struct('<BQHIQQ')       # opcode, record length, channel, sequence, log time, publish time
_REC = struct.Struct('<BQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


def _str(s: str) -> bytes:
    b = s.encode('utf-8')
    return _U32.pack(len(b)) + b


def _map(d: dict) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, content: bytes) -> bytes:
    return _REC.pack(op, len(content)) + content


class McapWriter:
    def __init__(self, stream, chunk_size: int = 1 << 20, compression: str = ''):
        if compression == 'zstd' and zstandard is None:
            raise RuntimeError('zstd compression needs the zstandard package')
        if compression == 'lz4' and lz4frame is None:
            raise RuntimeError('lz4 compression needs the lz4 package')
        if compression not in ('', 'zstd', 'lz4'):
            raise ValueError(f'unknown compression {compression!r}')
        self.stream = stream
        self.chunk_size = chunk_size
        self.compression = compression
        self._zstd = zstandard.ZstdCompressor() if compression == 'zstd' else None
        self.schemas: dict[int, bytes] = {}     # id -> record bytes
        self.channels: dict[int, bytes] = {}
        self.chunk_indexes: list[bytes] = []
        self.metadata_indexes: list[bytes] = []
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time = self.end_time = 0
        self.chunk_count = 0
        self.metadata_count = 0
        self.pos = 0
        self.data_crc = 0                 # CRC32 of everything written so far (the data section, until finish)
        self._reset_chunk()

    def _write(self, b: bytes):
        self.stream.write(b)
        self.pos += len(b)
        self.data_crc = zlib.crc32(b, self.data_crc)

    def _reset_chunk(self):
        self.buf = bytearray()
        self.index: dict[int, list] = {}
        self.c_start = self.c_end = None
        self.c_count = 0

    def start(self, profile: str = 'ros2', library: str = 'kamanbare-bag'):
        self._write(MAGIC)
        self._write(_record(0x01, _str(profile) + _str(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self.schemas) + 1
        rec = _record(0x03, _U16.pack(sid) + _str(name) + _str(encoding) + _U32.pack(len(data)) + data)
        self.schemas[sid] = rec
        self.flush_chunk()
        self._write(rec)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict) -> int:
        cid = len(self.channels) + 1
        rec = _record(0x04, _U16.pack(cid) + _U16.pack(schema_id) + _str(topic) + _str(message_encoding)
                      + _map(metadata))
        self.channels[cid] = rec
        self.channel_counts[cid] = 0
        self.flush_chunk()
        self._write(rec)
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0):
        buf = self.buf
        idx = self.index.get(channel_id)
        if idx is None:
            idx = self.index[channel_id] = []
        idx.append((log_time, len(buf)))
        buf += _MSG.pack(0x05, 22 + len(data), channel_id, sequence, log_time, publish_time)
        buf += data
        if self.c_count:
            if log_time < self.c_start:
                self.c_start = log_time
            elif log_time > self.c_end:
                self.c_end = log_time
        else:
            self.c_start = self.c_end = log_time
        self.c_count += 1
        if len(buf) >= self.chunk_size:
            self.flush_chunk()

    @property
    def pending_bytes(self) -> int:
        return len(self.buf)

    def flush_chunk(self):
        """Write the open chunk and its message indexes (nothing when empty)."""
        if not self.c_count:
            return
        raw = bytes(self.buf)
        if self.compression == 'zstd':
            data = self._zstd.compress(raw)
        elif self.compression == 'lz4':
            data = lz4frame.compress(raw)
        else:
            data = raw
        content = (_U64.pack(self.c_start) + _U64.pack(self.c_end) + _U64.pack(len(raw)) + _U32.pack(zlib.crc32(raw))
                   + _str(self.compression) + _U64.pack(len(data)))
        chunk_start = self.pos
        self._write(_REC.pack(0x06, len(content) + len(data)) + content)
        self._write(data)
        chunk_length = self.pos - chunk_start
        offsets = {}
        parts = []
        at = self.pos
        for cid, entries in self.index.items():
            body = b''.join(_U64.pack(t) + _U64.pack(o) for t, o in entries)
            rec = _record(0x07, _U16.pack(cid) + _U32.pack(len(body)) + body)
            offsets[cid] = at
            at += len(rec)
            parts.append(rec)
            self.channel_counts[cid] += len(entries)
        self._write(b''.join(parts))
        offs = b''.join(_U16.pack(c) + _U64.pack(o) for c, o in offsets.items())
        self.chunk_indexes.append(_record(0x08, _U64.pack(self.c_start) + _U64.pack(self.c_end) + _U64.pack(chunk_start)
                                          + _U64.pack(chunk_length) + _U32.pack(len(offs)) + offs
                                          + _U64.pack(at - chunk_start - chunk_length) + _str(self.compression)
                                          + _U64.pack(len(data)) + _U64.pack(len(raw))))
        if self.message_count == 0:
            self.start_time, self.end_time = self.c_start, self.c_end
        else:
            self.start_time = min(self.start_time, self.c_start)
            self.end_time = max(self.end_time, self.c_end)
        self.message_count += self.c_count
        self.chunk_count += 1
        self._reset_chunk()

    def add_metadata(self, name: str, data: dict):
        self.flush_chunk()
        offset = self.pos
        rec = _record(0x0C, _str(name) + _map(data))
        self._write(rec)
        self.metadata_count += 1
        self.metadata_indexes.append(_record(0x0D, _U64.pack(offset) + _U64.pack(len(rec)) + _str(name)))

    def finish(self):
        self.flush_chunk()
        self._write(_record(0x0F, _U32.pack(self.data_crc)))   # Data End with the data section's CRC
        summary_start = self.pos
        groups = []
        stats = (_U64.pack(self.message_count) + _U16.pack(len(self.schemas)) + _U32.pack(len(self.channels))
                 + _U32.pack(0) + _U32.pack(self.metadata_count) + _U32.pack(self.chunk_count)
                 + _U64.pack(self.start_time) + _U64.pack(self.end_time))
        counts = b''.join(_U16.pack(c) + _U64.pack(n) for c, n in self.channel_counts.items())
        stats += _U32.pack(len(counts)) + counts
        for op, recs in ((0x03, list(self.schemas.values())), (0x04, list(self.channels.values())),
                         (0x0B, [_record(0x0B, stats)]), (0x08, self.chunk_indexes),
                         (0x0D, self.metadata_indexes)):
            if recs:
                groups.append((op, b''.join(recs)))
        summary = bytearray()
        offsets = bytearray()
        for op, body in groups:
            offsets += _record(0x0E, bytes([op]) + _U64.pack(summary_start + len(summary)) + _U64.pack(len(body)))
            summary += body
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = _REC.pack(0x02, 20) + _U64.pack(summary_start) + _U64.pack(summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._write(bytes(summary))
        self._write(footer_head + _U32.pack(crc))
        self._write(MAGIC)
