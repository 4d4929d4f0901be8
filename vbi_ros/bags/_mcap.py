"""Low-level MCAP helpers: scanning a (possibly truncated) file and writing a summary section.

Used by :mod:`.recovery` (make a killed recording readable, in place) and :mod:`.info` (per-topic
time ranges from message indexes). Records are parsed with the ``mcap`` library's record
classes; only the walking over a damaged file is done here.
"""
from __future__ import annotations

import dataclasses
import io
import os
import struct
import zlib
from typing import BinaryIO, Dict, List, Optional, Tuple

import numpy as np
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message,
                          MessageIndex, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import breakup_chunk

from .errors import BagFormatError

MAGIC = b"\x89MCAP0\r\n"
_KNOWN_OPCODES = {int(op) for op in Opcode}
_FOOTER_LEN = 9 + 20


@dataclasses.dataclass
class ChannelStats:
    count: int = 0
    first_ns: Optional[int] = None
    last_ns: Optional[int] = None

    def add(self, t: int) -> None:
        self.count += 1
        if self.first_ns is None or t < self.first_ns:
            self.first_ns = t
        if self.last_ns is None or t > self.last_ns:
            self.last_ns = t

    def merge(self, other: "ChannelStats") -> None:
        if other.count == 0:
            return
        self.count += other.count
        self.first_ns = other.first_ns if self.first_ns is None else min(self.first_ns,
                                                                          other.first_ns)
        self.last_ns = other.last_ns if self.last_ns is None else max(self.last_ns,
                                                                       other.last_ns)


@dataclasses.dataclass
class ScannedChunk:
    start: int                      # offset of the chunk record
    end: int                        # offset just after the chunk record
    record: Chunk                   # with data (compressed) dropped after scanning
    message_count: int
    stats: Dict[int, ChannelStats]
    index: Dict[int, List[Tuple[int, int]]]   # channel -> [(log_time, offset in chunk)]
    index_offsets: Dict[int, int] = dataclasses.field(default_factory=dict)
    index_end: int = 0              # offset after its last message index record
    index_complete: bool = False


@dataclasses.dataclass
class ScanResult:
    size: int
    header: Optional[Header] = None
    data_start: int = 0             # offset after the header record
    keep_end: int = 0               # offset after the last record worth keeping
    schemas: Dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: Dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: List[Tuple[int, int, Metadata]] = dataclasses.field(default_factory=list)
    chunks: List[ScannedChunk] = dataclasses.field(default_factory=list)
    loose_stats: Dict[int, ChannelStats] = dataclasses.field(default_factory=dict)
    loose_messages: int = 0
    stop_reason: str = ""
    stop_offset: int = 0
    complete: bool = False          # a valid footer and closing magic were found

    @property
    def message_count(self) -> int:
        return sum(c.message_count for c in self.chunks) + self.loose_messages

    def channel_stats(self) -> Dict[int, ChannelStats]:
        out: Dict[int, ChannelStats] = {cid: ChannelStats() for cid in self.channels}
        for c in self.chunks:
            for cid, st in c.stats.items():
                out.setdefault(cid, ChannelStats()).merge(st)
        for cid, st in self.loose_stats.items():
            out.setdefault(cid, ChannelStats()).merge(st)
        return out

    def time_range(self) -> Tuple[Optional[int], Optional[int]]:
        stats = [s for s in self.channel_stats().values() if s.count]
        if not stats:
            return None, None
        return min(s.first_ns for s in stats), max(s.last_ns for s in stats)


class ForeignProfileError(BagFormatError):
    """The file is an MCAP of another profile than ros2 (not a rosbag2 file): not touched."""

    def __init__(self, profile: str):
        super().__init__(f"MCAP profile {profile!r} is not ros2; not a rosbag2 file")


def _exact(stream: ReadDataStream, length: int) -> None:
    if stream.count != length:
        raise ValueError(f"record has {length - stream.count} unexpected trailing bytes")


def _has_valid_tail(fh: BinaryIO, size: int) -> bool:
    if size < 2 * len(MAGIC) + _FOOTER_LEN:
        return False
    fh.seek(size - len(MAGIC) - _FOOTER_LEN)
    tail = fh.read(len(MAGIC) + _FOOTER_LEN)
    return tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER and \
        struct.unpack_from("<Q", tail, 1)[0] == 20


def scan(path: str, *, keep_chunk_data: bool = False) -> ScanResult:
    """Walk the records of an .mcap file from the start and stop at the first incomplete or
    invalid one (truncation, zero-filled tail after a power cut, bad chunk CRC...).

    Every chunk is decompressed and its CRC checked (when the writer stored one), so a chunk
    counts as complete only when all its bytes are there and intact.
    """
    size = os.path.getsize(path)
    res = ScanResult(size=size)
    with open(path, "rb") as fh:
        if fh.read(8) != MAGIC:
            res.stop_reason = "no MCAP magic at the start"
            return res
        pos = 8
        current: Optional[ScannedChunk] = None
        while True:
            res.stop_offset = pos
            head = fh.read(9)
            if len(head) < 9:
                res.stop_reason = "end of file" if not head else "truncated record header"
                break
            opcode, length = struct.unpack("<BQ", head)
            if opcode not in _KNOWN_OPCODES:
                res.stop_reason = f"invalid opcode 0x{opcode:02x}"
                break
            if pos + 9 + length > size:
                res.stop_reason = f"truncated {Opcode(opcode).name} record"
                break
            body = fh.read(length)
            end = pos + 9 + length
            try:
                stream = ReadDataStream(io.BytesIO(body))
                if opcode == Opcode.HEADER:
                    if res.header is not None:
                        raise ValueError("second header")
                    header = Header.read(stream)
                    _exact(stream, length)
                    if header.profile != "ros2":
                        if header.profile.isprintable() and header.profile:
                            raise ForeignProfileError(header.profile)
                        raise ValueError("header without profile")
                    res.header = header
                    res.data_start = res.keep_end = end
                elif res.header is None:
                    raise ValueError("first record is not a header")
                elif opcode == Opcode.SCHEMA:
                    sch = Schema.read(stream)
                    _exact(stream, length)
                    if not sch.id or not sch.name or sch.encoding not in ("ros2msg", "ros2idl"):
                        raise ValueError("not a ROS 2 schema")
                    res.schemas[sch.id] = sch
                    res.keep_end = end
                elif opcode == Opcode.CHANNEL:
                    c = Channel.read(stream)
                    _exact(stream, length)
                    if c.schema_id not in res.schemas or not c.topic.startswith("/"):
                        raise ValueError("channel without a known schema")
                    res.channels[c.id] = c
                    res.keep_end = end
                elif opcode == Opcode.METADATA:
                    m = Metadata.read(stream)
                    _exact(stream, length)
                    if not m.name:
                        raise ValueError("metadata without a name")
                    res.metadata.append((pos, end - pos, m))
                    if m.name != "rosbag2":       # re-written by recover; droppable at the end
                        res.keep_end = end
                elif opcode == Opcode.CHUNK:
                    chunk = Chunk.read(stream)
                    _exact(stream, length)
                    current = _scan_chunk(chunk, pos, end, res, keep_chunk_data)
                    res.chunks.append(current)
                    res.keep_end = end
                    pos = end
                    continue
                elif opcode == Opcode.MESSAGE_INDEX:
                    mi = MessageIndex.read(stream)
                    _exact(stream, length)
                    if current is not None and current.index_end == pos and \
                            mi.channel_id in current.index:
                        current.index_offsets[mi.channel_id] = pos
                        current.index_end = end
                        if set(current.index) <= set(current.index_offsets):
                            current.index_complete = True
                            res.keep_end = end
                    else:
                        raise ValueError("message index that follows no chunk")
                elif opcode == Opcode.MESSAGE:
                    msg = Message.read(stream, length)
                    if msg.channel_id not in res.channels:
                        raise ValueError("message on an unknown channel")
                    res.loose_stats.setdefault(msg.channel_id, ChannelStats()).add(msg.log_time)
                    res.loose_messages += 1
                    res.keep_end = end
                elif opcode == Opcode.ATTACHMENT:
                    crc = struct.unpack_from("<I", body, len(body) - 4)[0]
                    if crc and zlib.crc32(body[:-4]) != crc:
                        raise ValueError("attachment CRC mismatch")
                    res.keep_end = end
                elif opcode == Opcode.DATA_END:
                    res.stop_reason = "data end"
                    res.complete = _has_valid_tail(fh, size)
                    fh.seek(end)
                    break
                else:
                    res.stop_reason = f"unexpected {Opcode(opcode).name} in the data section"
                    break
            except ForeignProfileError:
                raise
            except Exception as exc:  # noqa: BLE001 - any parse failure ends the good part
                res.stop_reason = f"corrupt {Opcode(opcode).name} record: {exc}"
                break
            if opcode != Opcode.CHUNK and opcode != Opcode.MESSAGE_INDEX:
                current = None
            pos = end
    # message index records that do not cover every channel of their chunk are not kept
    for c in res.chunks:
        if not c.index_complete:
            c.index_offsets.clear()
            c.index_end = c.end
    res.metadata = [m for m in res.metadata if m[0] + m[1] <= res.keep_end]
    return res


def _scan_chunk(chunk: Chunk, start: int, end: int, res: ScanResult,
                keep_data: bool) -> ScannedChunk:
    records = breakup_chunk(chunk, validate_crc=True)
    if len(records) == 0 and chunk.uncompressed_size:
        raise ValueError("empty chunk")
    stats: Dict[int, ChannelStats] = {}
    index: Dict[int, List[Tuple[int, int]]] = {}
    # offsets of the messages inside the uncompressed chunk, for regenerated message indexes
    offset = 0
    n = 0
    for rec in records:
        if isinstance(rec, Schema):
            res.schemas[rec.id] = rec
            rec_len = 9 + 2 + 4 + len(rec.name.encode()) + 4 + len(rec.encoding.encode()) + \
                4 + len(rec.data)
        elif isinstance(rec, Channel):
            res.channels[rec.id] = rec
            rec_len = 9 + 2 + 2 + 4 + len(rec.topic.encode()) + 4 + \
                len(rec.message_encoding.encode()) + 4 + \
                sum(8 + len(k.encode()) + len(v.encode()) for k, v in rec.metadata.items())
        elif isinstance(rec, Message):
            stats.setdefault(rec.channel_id, ChannelStats()).add(rec.log_time)
            index.setdefault(rec.channel_id, []).append((rec.log_time, offset))
            rec_len = 9 + 22 + len(rec.data)
            n += 1
        else:
            raise ValueError(f"unexpected record {type(rec).__name__} in chunk")
        offset += rec_len
    if offset != chunk.uncompressed_size:
        raise ValueError("chunk records do not fill the chunk")
    if not keep_data:
        chunk = dataclasses.replace(chunk, data=b"")
    return ScannedChunk(start=start, end=end, record=chunk, message_count=n, stats=stats,
                        index=index, index_end=end, index_complete=not index)


# ---------------------------------------------------------------------------------------------
# writing the end of a file


def write_tail(fh: BinaryIO, offset: int, scan_result: ScanResult,
               extra_metadata: List[Metadata]) -> int:
    """Truncate ``fh`` at ``offset`` and write what a cleanly closed file has after its last
    chunk: missing message indexes of the last chunk, ``extra_metadata`` records, DataEnd,
    the summary section (schemas, channels, statistics, chunk and metadata indexes, summary
    offsets) and the footer -- the same groups, in the same order, as ``mcap.writer.Writer``.
    Returns the new file size."""
    fh.seek(offset)
    fh.truncate(offset)
    out = RecordBuilder()
    chunk_indexes: List[ChunkIndex] = []
    for c in scan_result.chunks:
        rec = c.record
        ci = ChunkIndex(
            message_start_time=rec.message_start_time, message_end_time=rec.message_end_time,
            chunk_start_offset=c.start, chunk_length=c.end - c.start,
            message_index_offsets=dict(c.index_offsets),
            message_index_length=(c.index_end - c.end) if c.index_complete else 0,
            compression=rec.compression,
            compressed_size=c.end - c.start - 9 - 8 - 8 - 8 - 4 - 4 -
            len(rec.compression.encode()) - 8,
            uncompressed_size=rec.uncompressed_size)
        if not c.index_complete and c.end == offset:   # the last chunk: regenerate them
            start = offset + out.count
            for cid in sorted(c.index):
                ci.message_index_offsets[cid] = offset + out.count
                MessageIndex(channel_id=cid, records=c.index[cid]).write(out)
            ci.message_index_length = offset + out.count - start
        chunk_indexes.append(ci)

    metadata_indexes = [MetadataIndex(offset=o, length=n, name=m.name)
                        for o, n, m in scan_result.metadata]
    for m in extra_metadata:
        start = offset + out.count
        m.write(out)
        metadata_indexes.append(MetadataIndex(offset=start, length=offset + out.count - start,
                                              name=m.name))
    DataEnd(data_section_crc=0).write(out)
    summary_start = offset + out.count

    stats = scan_result.channel_stats()
    t0, t1 = scan_result.time_range()
    summary = RecordBuilder()
    offsets: List[SummaryOffset] = []

    def group(opcode: int, records) -> None:
        begin = summary.count
        for r in records:
            r.write(summary)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                     group_length=summary.count - begin))

    group(Opcode.SCHEMA, [scan_result.schemas[k] for k in sorted(scan_result.schemas)])
    group(Opcode.CHANNEL, [scan_result.channels[k] for k in sorted(scan_result.channels)])
    group(Opcode.STATISTICS, [Statistics(
        attachment_count=0, channel_count=len(scan_result.channels),
        channel_message_counts={cid: s.count for cid, s in sorted(stats.items()) if s.count},
        chunk_count=len(scan_result.chunks), message_count=scan_result.message_count,
        message_end_time=t1 or 0, message_start_time=t0 or 0,
        metadata_count=len(metadata_indexes), schema_count=len(scan_result.schemas))])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + summary.count
    for o in offsets:
        o.write(summary)
    summary_data = summary.end()
    crc = zlib.crc32(summary_data)
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                 summary_offset_start), crc)
    fh.write(out.end())
    fh.write(summary_data)
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=crc).write(footer)
    fh.write(footer.end())
    fh.write(MAGIC)
    fh.flush()
    return fh.tell()


def read_message_index_times(fh: BinaryIO, chunk_index: ChunkIndex) -> Dict[int, np.ndarray]:
    """Log times per channel of one chunk, from its message index records (no decompression)."""
    out: Dict[int, np.ndarray] = {}
    if not chunk_index.message_index_length:
        return out
    fh.seek(chunk_index.chunk_start_offset + chunk_index.chunk_length)
    data = fh.read(chunk_index.message_index_length)
    pos = 0
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if opcode == Opcode.MESSAGE_INDEX:
            cid, n = struct.unpack_from("<HI", data, body)
            arr = np.frombuffer(data, dtype="<u8", count=n // 8, offset=body + 6)
            out[cid] = arr[0::2]
        pos = body + length
    return out
