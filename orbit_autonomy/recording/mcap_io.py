"""MCAP files the way ``ros2 bag record -s mcap`` writes them, and reading them back safely.

Writing follows rosbag2's MCAP storage plugin (Jazzy, bag format version 9):

* header profile ``ros2``; one schema per type, named ``pkg/msg/Type``,
  encoding ``ros2msg``, data the full concatenated definition;
* channels with message encoding ``cdr`` and metadata ``offered_qos_profiles``
  (a YAML list with the full keys) and ``topic_type_hash`` (RIHS01);
* a ``rosbag2`` metadata record with ``ROS_DISTRO`` and ``serialized_metadata``
  (the ``rosbag2_bagfile_information`` YAML ``ros2 bag info`` reads);
* log time = receive time on the recorder's clock, publish time = source time.

The output is one bare ``.mcap`` file rather than a rosbag2 folder with
``metadata.yaml``: Foxglove opens it directly, Jazzy's ``ros2 bag info/play``
take a bare ``.mcap`` (the plugin reads the summary and the ``rosbag2``
record), and a run folder stays one file per recording.

Reading scans records in file order and stops cleanly at the first damaged
or missing record, so a recording whose writer was killed gives back every
complete chunk. Knows nothing about orbits.
"""
from __future__ import annotations

import json
import os
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from orbit_autonomy.recording import msgdefs

__all__ = ['McapRecorderWriter', 'qos_to_yaml', 'scan', 'ScanResult', 'iter_messages',
           'NotMcapError', 'main_info', 'format_info']

_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}
LIBRARY = 'orbit_autonomy mcap_io 0.1.0'


#: What reading a cut or damaged file raises (found by cutting and flipping bytes of
#: recordings in every compression): McapError (EndOfFile, RecordLengthLimitExceeded),
#: ValueError (CRCValidationError, UnicodeDecodeError of a name), struct.error (a cut
#: record header), OverflowError (a damaged length) and zstd's ZstdError. Anything else
#: is not damage (a bug, MemoryError, an interrupt) and is not reported as such.
_DAMAGE = (McapError, ValueError, EOFError, struct.error, OverflowError, zstandard.ZstdError)


class NotMcapError(ValueError):
    """The file is not an MCAP file at all."""


def _duration_dict(d) -> dict:
    """rmw duration (rclpy Duration) → {'sec', 'nsec'}; 0 and 'infinite' as rosbag2 writes."""
    ns = d.nanoseconds if hasattr(d, 'nanoseconds') else int(d)
    if ns <= 0 or ns >= 9223372036854775807:
        return dict(_INFINITE) if ns else {'sec': 0, 'nsec': 0}
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dict(qos) -> dict:
    """One rclpy QoSProfile as rosbag2's (v9) offered_qos_profiles entry."""
    def name(policy) -> str:
        return policy.name.lower()
    return {
        'history': name(qos.history),
        'depth': int(qos.depth),
        'reliability': name(qos.reliability),
        'durability': name(qos.durability),
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': name(qos.liveliness),
        'liveliness_lease_duration': _duration_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def qos_to_yaml(profiles) -> str:
    """The ``offered_qos_profiles`` channel metadata for a list of QoSProfiles (or dicts)."""
    items = [p if isinstance(p, dict) else qos_to_dict(p) for p in profiles]
    return yaml.safe_dump(items, sort_keys=False).strip() if items else ''


@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    qos: list
    type_hash: str
    count: int = 0


class McapRecorderWriter:
    """Writes serialized ROS 2 messages to one MCAP file with rosbag2's conventions.

    Thread-safe. ``flush_interval_s``: the open chunk is written out at least
    this often, so a killed process loses at most that much.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024, flush_interval_s: float = 1.0) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, "
                             f'not {compression!r}')
        if chunk_size < 1024:
            raise ValueError('chunk_size must be at least 1024 bytes')
        if not flush_interval_s > 0:
            raise ValueError('flush_interval_s must be positive')
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f'cannot record to {self.path}: it is a folder, not a file path')
        if not self.path.parent.is_dir():
            # Not created on the fly: a mistyped folder should stop the recorder at once,
            # not scatter recordings into new folders.
            raise ValueError(f'cannot record to {self.path}: the folder {self.path.parent} '
                             'does not exist')
        self.compression = compression
        self.flush_interval_s = flush_interval_s
        try:
            self._file = open(self.path, 'wb')
            self._writer = Writer(self._file, chunk_size=chunk_size,
                                  compression=_COMPRESSION[compression])
            self._writer.start(profile='ros2', library=LIBRARY)
            self._file.flush()               # an unwritable target fails here, at start-up
        except OSError as exc:
            raise ValueError(f'cannot record to {self.path}: '
                             f'{exc.strerror or type(exc).__name__}') from None
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self._start_ns: int | None = None
        self._end_ns = 0
        self.message_count = 0
        self.closed = False

    @property
    def topics(self) -> dict[str, _Topic]:
        return dict(self._topics)

    def add_topic(self, topic: str, type_name: str, offered_qos=(), type_hash: str = '') -> None:
        """Register a topic (schema from the installed .msg files); once per topic.

        ``type_hash``: the publishers' RIHS01 hash as the graph reports it; the
        installed type description's hash when not given.
        """
        with self._lock:
            if topic in self._topics:
                return
            if type_name not in self._schemas:
                definition = msgdefs.message_definition(type_name)
                self._schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding='ros2msg', data=definition.encode())
            qos = [q if isinstance(q, dict) else qos_to_dict(q) for q in offered_qos]
            thash = type_hash or msgdefs.type_hash(type_name)
            metadata = {'offered_qos_profiles': qos_to_yaml(qos), 'topic_type_hash': thash}
            cid = self._writer.register_channel(topic=topic, message_encoding='cdr',
                                                schema_id=self._schemas[type_name],
                                                metadata=metadata)
            self._topics[topic] = _Topic(topic, type_name, cid, qos, thash)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message; flushes when the interval has passed."""
        with self._lock:
            if self.closed:
                return
            t = self._topics[topic]
            self._writer.add_message(channel_id=t.channel_id, log_time=int(log_time_ns),
                                     data=bytes(data), publish_time=int(publish_time_ns),
                                     sequence=t.count)
            t.count += 1
            self.message_count += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = int(log_time_ns)
            self._end_ns = max(self._end_ns, int(log_time_ns))
            if time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()

    def maybe_flush(self) -> None:
        """Flush if the interval has passed (call from a timer so idle topics flush too)."""
        with self._lock:
            if not self.closed and time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()

    def _flush_locked(self) -> None:
        self._writer.flush()
        self._file.flush()
        self._last_flush = time.monotonic()

    def bag_metadata(self) -> dict:
        """rosbag2_bagfile_information (version 9) for what has been written."""
        start = self._start_ns or 0
        duration = self._end_ns - start if self.message_count else 0
        return {'rosbag2_bagfile_information': {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.type_name,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.qos,
                                    'type_description_hash': t.type_hash},
                 'message_count': t.count} for t in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': self.message_count}],
            'custom_data': {'recorder': LIBRARY},
            'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
        }}

    def close(self) -> None:
        """Write the rosbag2 metadata record and the summary, and close the file."""
        with self._lock:
            if self.closed:
                return
            self._writer.add_metadata('rosbag2', {
                'ROS_DISTRO': os.environ.get('ROS_DISTRO', 'jazzy'),
                'serialized_metadata': yaml.safe_dump(self.bag_metadata(), sort_keys=False),
            })
            self._writer.finish()
            self._file.close()
            self.closed = True


# ------------------------------------------------------------------------- reading

@dataclass
class ChannelInfo:
    id: int
    topic: str
    type_name: str
    encoding: str
    metadata: dict
    count: int = 0


@dataclass
class ScanResult:
    """What a file holds, read up to its last intact record."""

    path: Path
    size_bytes: int
    profile: str = ''
    library: str = ''
    complete: bool = False
    error: str = ''
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    compression: set = field(default_factory=set)
    metadata: dict[str, dict] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9


def _records(path: Path, result: ScanResult) -> Iterator:
    """Records in file order; stops (recording why) at the first bad or missing byte."""
    with open(path, 'rb') as f:
        head = f.read(8)
        if head[:5] != b'\x89MCAP':
            raise NotMcapError(f'{path} is not an MCAP file (it does not start with the MCAP '
                               'magic bytes)')
        f.seek(0)
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    result.compression.add(rec.compression or 'none')
                    # lz4 reports corrupt frames as RuntimeError; only then is it damage.
                    damage = _DAMAGE + ((RuntimeError,) if rec.compression == 'lz4' else ())
                    try:
                        inner = breakup_chunk(rec, validate_crc=True)
                    except damage as exc:
                        result.error = f'damaged chunk: {type(exc).__name__}: {exc}'
                        return
                    yield from inner
                else:
                    yield rec
        except _DAMAGE + (OSError,) as exc:
            result.error = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__


def iter_messages(path: str | os.PathLike, result: ScanResult | None = None
                  ) -> Iterator[tuple[ChannelInfo, Message]]:
    """(channel, message) in file order, as far as the file is intact.

    Fills ``result`` (schemas, channels, counts, completeness) as it goes.
    Raises ``NotMcapError`` for a file that is not MCAP.
    """
    path = Path(path)
    res = result if result is not None else ScanResult(path, path.stat().st_size)
    for rec in _records(path, res):
        if isinstance(rec, Header):
            res.profile, res.library = rec.profile, rec.library
        elif isinstance(rec, Schema):
            res.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            if rec.id not in res.channels:
                schema = res.schemas.get(rec.schema_id)
                res.channels[rec.id] = ChannelInfo(rec.id, rec.topic,
                                                   schema.name if schema else '',
                                                   rec.message_encoding, dict(rec.metadata))
        elif isinstance(rec, Message):
            ch = res.channels.get(rec.channel_id)
            if ch is None:
                continue
            ch.count += 1
            res.message_count += 1
            res.start_ns = rec.log_time if res.start_ns is None else min(res.start_ns,
                                                                           rec.log_time)
            res.end_ns = rec.log_time if res.end_ns is None else max(res.end_ns, rec.log_time)
            yield ch, rec
        elif isinstance(rec, Metadata):
            res.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, DataEnd):
            pass
        elif isinstance(rec, Footer):
            res.complete = not res.error


def scan(path: str | os.PathLike) -> ScanResult:
    """Summary of a recording (reads it all; stops at damage)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'{path} does not exist or is not a file')
    res = ScanResult(path, path.stat().st_size)
    for _ in iter_messages(path, res):
        pass
    return res


def _fmt_time(ns: int | None) -> str:
    if ns is None:
        return '-'
    return f'{ns * 1e-9:.9f} s'


def info_dict(res: ScanResult) -> dict:
    return {
        'path': str(res.path), 'size_bytes': res.size_bytes, 'profile': res.profile,
        'library': res.library, 'complete': res.complete, 'error': res.error,
        'duration_s': res.duration_s, 'start_ns': res.start_ns, 'end_ns': res.end_ns,
        'message_count': res.message_count, 'compression': sorted(res.compression),
        'ros_distro': res.metadata.get('rosbag2', {}).get('ROS_DISTRO', ''),
        'topics': [{'topic': c.topic, 'type': c.type_name, 'count': c.count,
                    'serialization_format': c.encoding}
                   for c in sorted(res.channels.values(), key=lambda c: c.topic)],
    }


def format_info(res: ScanResult) -> str:
    d = info_dict(res)
    lines = [
        f'Files:             {res.path.name}',
        f'Bag size:          {res.size_bytes / 1024:.1f} KiB',
        'Storage id:        mcap',
        f'Profile:           {res.profile or "-"}   library: {res.library or "-"}',
        f'Duration:          {res.duration_s:.3f} s',
        f'Start:             {_fmt_time(res.start_ns)}',
        f'End:               {_fmt_time(res.end_ns)}',
        f'Messages:          {res.message_count}',
        f'Compression:       {", ".join(d["compression"]) or "none"} (chunks)',
        'Topic information:',
    ]
    width = max([len(t['topic']) for t in d['topics']] + [5])
    for t in d['topics']:
        lines.append(f'  Topic: {t["topic"]:{width}s} | Type: {t["type"]} | '
                     f'Count: {t["count"]} | Serialization Format: {t["serialization_format"]}')
    if not res.complete:
        lines.append(f'INCOMPLETE: the file ends early or is damaged ({res.error or "no footer"});'
                     f' recovered {res.message_count} messages up to the last intact record.')
    return '\n'.join(lines)


def main_info(args) -> int:
    try:
        res = scan(args.mcap)
    except (NotMcapError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f'orbit_autonomy info: {exc}', file=sys.stderr)
        return 2
    if args.json:
        json.dump(info_dict(res), sys.stdout)
        print()
    else:
        print(format_info(res))
    return 0 if res.complete else 1
