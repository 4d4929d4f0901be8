"""Make a bag readable again after SIGKILL, a power cut or a full disk.

``recover(bag_dir)`` repairs every .mcap file of the bag **in place** (so it works on a disk
that is still nearly full) and rewrites ``metadata.yaml``:

1. Each file is walked record by record from its start (:func:`._mcap.scan`); the walk stops
   at the first record that is cut off or damaged (a zero-filled tail after a power cut, a
   chunk whose CRC or decompression fails). Every chunk before that point is complete and is
   kept, with all its messages; the incomplete chunk and anything after it are dropped.
2. The file is truncated there and completed like a cleanly closed one: message indexes of the
   last chunk if they were cut, the ``rosbag2`` metadata record, DataEnd, the summary section
   (schemas, channels, statistics, chunk and metadata indexes) and the footer.
3. ``metadata.yaml`` is rebuilt from what the files now hold: topics (type, QoS and type hash
   from the channel records), per-topic and per-file message counts, start and duration;
   ``custom_data`` is kept from the old metadata.yaml or rebuilt from the provenance record.

Files that are already complete are left untouched (``force=True`` repairs them anyway).
What is lost is bounded by the writer's chunking (see :mod:`.writer`): the chunk that was in
memory or being written when the process died.
"""
from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Dict, List, Optional

from mcap.records import Metadata
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from . import _mcap
from . import metadata as md
from .errors import DISK_FULL_ERRNOS, BagDiskFullError, BagFormatError
from .provenance import PROVENANCE


@dataclasses.dataclass
class FileRecovery:
    path: str
    action: str                 # "ok" (already complete), "repaired", "recreated-empty"
    messages: int
    chunks: int
    dropped_bytes: int          # bytes cut off (incomplete chunk, garbage, old summary)
    stop_reason: str


@dataclasses.dataclass
class RecoverReport:
    bag_dir: Path
    files: List[FileRecovery]
    message_count: int
    topic_counts: Dict[str, int]
    start_ns: Optional[int]
    end_ns: Optional[int]

    @property
    def repaired(self) -> bool:
        return any(f.action != "ok" for f in self.files)


def _split_index(path: Path) -> tuple:
    m = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(m.group(1)) if m else 1 << 30, path.name)


def bag_files(bag_dir: Path, old: Optional[dict] = None) -> List[Path]:
    """The .mcap files of a bag: those metadata.yaml lists plus any other in the directory
    (a crash right after a split leaves a file metadata.yaml does not know yet)."""
    names = set(p.name for p in bag_dir.glob("*.mcap"))
    if old:
        names |= {Path(p).name for p in old.get("relative_file_paths") or []
                  if (bag_dir / Path(p).name).exists()}
    return sorted((bag_dir / n for n in names), key=_split_index)


def _type_hash_from_schema(msgtype: str, schema_text: str) -> str:
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        store.register(get_types_from_msg(schema_text, msgtype))
        return store.hash_rihs01(msgtype)
    except Exception:  # noqa: BLE001 - a hash is nice to have, not required to read the bag
        return ""


def collect_topics(scans: List[_mcap.ScanResult],
                   old: Optional[dict] = None) -> List[md.TopicEntry]:
    """Topic entries of metadata.yaml from the channels of the scanned files."""
    old_topics = {}
    for t in (old or {}).get("topics_with_message_count") or []:
        tm = t.get("topic_metadata") or {}
        if "name" in tm:
            old_topics[tm["name"]] = tm
    topics: Dict[str, md.TopicEntry] = {}
    for res in scans:
        stats = res.channel_stats()
        for cid in sorted(res.channels):
            ch = res.channels[cid]
            schema = res.schemas.get(ch.schema_id)
            msgtype = schema.name if schema else old_topics.get(ch.topic, {}).get("type", "")
            entry = topics.get(ch.topic)
            if entry is None:
                type_hash = ch.metadata.get("topic_type_hash") or \
                    old_topics.get(ch.topic, {}).get("type_description_hash") or \
                    (_type_hash_from_schema(msgtype, schema.data.decode()) if schema else "")
                entry = md.TopicEntry(
                    name=ch.topic, msgtype=msgtype, type_hash=type_hash,
                    qos=md.parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                    serialization_format=ch.message_encoding or "cdr")
                topics[ch.topic] = entry
            entry.message_count += stats.get(cid, _mcap.ChannelStats()).count
    # topics whose channel records were all lost (with the first chunk) hold no message and
    # have no schema any more: they are left out, so that metadata.yaml describes the files.
    return list(topics.values())


def _custom_data(scans: List[_mcap.ScanResult], old: Optional[dict]) -> Dict[str, str]:
    if old and isinstance(old.get("custom_data"), dict):
        return {str(k): str(v) for k, v in old["custom_data"].items()}
    for res in scans:
        for _, _, m in res.metadata:
            if m.name == PROVENANCE:
                return {f"vbi_ros.{k}": v for k, v in m.metadata.items()
                        if k in ("package_version", "source_revision", "source_dirty", "host",
                                 "start_time", "rig_file", "run_id")}
    return {}


def _write_empty(path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="ros2", library="vbi_ros recover")
        w.finish()
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def recover(bag_dir, *, force: bool = False) -> RecoverReport:
    """Repair the bag directory ``bag_dir`` in place; see the module docstring."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagFormatError(f"{bag_dir} is not a bag directory")
    try:
        old = md.read_metadata_yaml(bag_dir)
    except (FileNotFoundError, BagFormatError):
        old = None
    paths = bag_files(bag_dir, old)
    if not paths:
        raise BagFormatError(f"{bag_dir} holds no .mcap file")
    scans = [_mcap.scan(str(p)) for p in paths]

    files = []
    for p, res in zip(paths, scans):
        t0, t1 = res.time_range()
        files.append(md.FileEntry(path=p.name, message_count=res.message_count, start_ns=t0,
                                  end_ns=t1))
    topics = collect_topics(scans, old)
    info = md.build_metadata(files, topics, _custom_data(scans, old))
    serialized = md.serialized_metadata(info)

    report_files = []
    for p, res in zip(paths, scans):
        if res.complete and not force:
            action = "ok"
            dropped = 0
        elif res.header is None:
            dropped = res.size
            _write_empty(p)
            action = "recreated-empty"
        else:
            dropped = res.size - res.keep_end
            try:
                with open(p, "r+b") as fh:   # truncating first frees the partial chunk
                    _mcap.write_tail(fh, res.keep_end, res,
                                     [Metadata(name="rosbag2",
                                               metadata={"serialized_metadata": serialized})])
                    os.fsync(fh.fileno())
            except OSError as exc:
                if exc.errno in DISK_FULL_ERRNOS:   # still full: run recover again later
                    raise BagDiskFullError(p, bag_dir, exc) from exc
                raise
            action = "repaired"
        report_files.append(FileRecovery(path=p.name, action=action,
                                         messages=res.message_count, chunks=len(res.chunks),
                                         dropped_bytes=dropped, stop_reason=res.stop_reason))
    md.write_metadata_yaml(bag_dir, info)
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    return RecoverReport(bag_dir=bag_dir, files=report_files,
                         message_count=sum(f.message_count for f in files),
                         topic_counts={t.name: t.message_count for t in topics},
                         start_ns=min(starts) if starts else None,
                         end_ns=max(ends) if ends else None)


def format_recover(report: RecoverReport) -> str:
    lines = [f"Bag: {report.bag_dir}"]
    for f in report.files:
        extra = f", dropped {f.dropped_bytes} bytes ({f.stop_reason})" if f.action != "ok" \
            else ""
        lines.append(f"  {f.path}: {f.action}, {f.messages} messages in {f.chunks} chunks"
                     f"{extra}")
    lines.append(f"Messages kept: {report.message_count}")
    for name, n in report.topic_counts.items():
        lines.append(f"  {name}: {n}")
    lines.append("metadata.yaml rewritten")
    return "\n".join(lines)
