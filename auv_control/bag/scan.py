"""
Sequential, damage-tolerant reading of a bag's MCAP files (ROS-free).

:func:`read_messages <auv_control.bag.reader.read_messages>` goes through rosbags,
which needs ``metadata.yaml`` and an MCAP summary: a bag whose recorder was killed has
neither. This module reads the records of each MCAP file in file order, the way the
writer wrote them, and stops at the first record that is cut short (a file truncated
mid-write) or whose chunk fails its CRC or decompression. Everything before that point
is delivered; the scan says where and why it stopped. It is the base of
``auv bag info``, ``auv bag reindex`` and ``auv analyze``.

:func:`decode` deserializes a CDR payload with the rosbags Jazzy typestore, accepting
the trailing bytes ``rclpy.serialization.serialize_message`` leaves after some messages
(an empty ``float64[]``, e.g. ``JointState.velocity``, makes it report a buffer 8 bytes
longer than the data), which ``Typestore.deserialize_cdr`` rejects as a size mismatch.
:func:`header_stamp_ns` reads a stamped message's ``header.stamp`` straight from the
payload without deserializing it.

Without per-message callbacks (``auv bag info``, ``auv analyze``), chunks are read
without a Python object per message: each chunk is decompressed once, its records are
walked with one ``struct`` unpack each, and the messages are handed over as a
:class:`MessageBlock` (arrays of channel ids, log times and payload offsets into the
uncompressed chunk); the per-channel counts and times are updated with numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from io import BytesIO
import os
from pathlib import Path
import re
import struct
from typing import Callable, Dict, List, Optional, Tuple
import zlib

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Chunk, DataEnd, Footer, Header, Message,
                          Metadata, Schema, Statistics)
from mcap.stream_reader import breakup_chunk
import numpy as np
import yaml

from .writer import BagError, typestore

MCAP_MAGIC = b'\x89MCAP0\r\n'
#: The libyaml safe loader when PyYAML has it (metadata.yaml holds every QoS profile).
YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
#: Trailing bytes after a CDR message that :func:`decode` accepts (rclpy leaves up to 8
#: after an empty float64 sequence, CDR allows 3 of final padding).
MAX_TRAILING_BYTES = 16

#: ``on_message(topic, msg_type, log_time_ns, data)``
MessageCallback = Callable[[str, str, int, bytes], None]
#: ``on_record(message_record)``: the MCAP record itself (channel id, sequence, times)
RecordCallback = Callable[[Message], None]
#: ``progress(bytes read, bytes in all files)``
ProgressCallback = Callable[[int, int], None]
_RECORD_HEAD = struct.Struct('<BQ')
#: Bytes of a message record before its payload: channel id, sequence, log and publish time.
_MESSAGE_HEAD = 22


@dataclass
class MessageBlock:
    """
    The messages of one chunk (or one unchunked message) as arrays, without objects.

    Attributes
    ----------
    data : numpy.ndarray
        The uncompressed records (uint8).
    channel_id : numpy.ndarray
        Channel id of each message (int64), in file order.
    log_ns : numpy.ndarray
        Log time of each message (int64 ns).
    offset, size : numpy.ndarray
        Where each CDR payload starts in ``data`` and its length (int64 bytes).

    """

    data: np.ndarray
    channel_id: np.ndarray
    log_ns: np.ndarray
    offset: np.ndarray
    size: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.offset)

    def payload(self, i: int) -> bytes:
        """Return the payload of message ``i``."""
        o = int(self.offset[i])
        return self.data[o:o + int(self.size[i])].tobytes()


#: ``on_block(file_scan, block)``: the messages of a known channel, a chunk at a time
BlockCallback = Callable[['FileScan', MessageBlock], None]


@dataclass
class FileScan:
    """
    What a sequential read of one MCAP file found.

    Attributes
    ----------
    path : Path
        The file.
    size_bytes : int
        Its size.
    header : Header or None
        The MCAP header record (profile, library).
    schemas, channels : dict
        By id, from the data section (a summary repeats them; repeats are ignored).
    metadata : list of (str, dict)
        Metadata records (name, key/value map), in file order.
    attachments : list of Attachment
        Attachment records.
    counts : dict of int to int
        Messages per channel id.
    first_ns, last_ns : dict of int to int
        First and last log time (ns) per channel id.
    chunks : int
        Complete chunks read.
    compression : str
        Compression of the first chunk ('' for none).
    data_end, footer : bool
        Whether the data-end record and the footer were reached: a file that a writer
        closed has both; a killed writer's file has neither.
    statistics : Statistics or None
        The summary's statistics record, if any.
    valid_bytes : int
        Bytes up to the end of the last record read whole.
    stopped : str
        Why reading stopped before the footer ('' when the footer was reached).
    orphans : int
        Messages whose channel was never defined (skipped).

    """

    path: Path
    size_bytes: int = 0
    header: Optional[Header] = None
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    metadata: List[Tuple[str, Dict[str, str]]] = field(default_factory=list)
    attachments: List[Attachment] = field(default_factory=list)
    counts: Dict[int, int] = field(default_factory=dict)
    first_ns: Dict[int, int] = field(default_factory=dict)
    last_ns: Dict[int, int] = field(default_factory=dict)
    chunks: int = 0
    compression: str = ''
    data_end: bool = False
    footer: bool = False
    statistics: Optional[Statistics] = None
    valid_bytes: int = 0
    stopped: str = ''
    orphans: int = 0

    @property
    def complete(self) -> bool:
        """Return True when the file ends in a footer (its writer finished it)."""
        return self.footer and not self.stopped

    @property
    def messages(self) -> int:
        """Return the number of messages read."""
        return sum(self.counts.values())

    @property
    def lost_bytes(self) -> int:
        """Return the bytes after the last whole record (a truncated tail)."""
        return self.size_bytes - self.valid_bytes

    def schema_name(self, channel_id: int) -> str:
        """Return the message type of a channel ('' if its schema is unknown)."""
        ch = self.channels.get(channel_id)
        schema = self.schemas.get(ch.schema_id) if ch is not None else None
        return schema.name if schema is not None else ''

    def summary_counts_agree(self) -> Optional[bool]:
        """Return whether the summary's statistics match the messages read (None: none)."""
        if self.statistics is None:
            return None
        return ({k: v for k, v in self.statistics.channel_message_counts.items() if v}
                == {k: v for k, v in self.counts.items() if v})


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def scan_file(path: str | os.PathLike, on_message: Optional[MessageCallback] = None,
              on_record: Optional[RecordCallback] = None,
              on_block: Optional[BlockCallback] = None,
              progress: Optional[ProgressCallback] = None, progress_base: int = 0,
              progress_total: int = 0) -> FileScan:
    """
    Read an MCAP file record by record, stopping at the first damaged record.

    Parameters
    ----------
    path : path
        The MCAP file.
    on_message : callable, optional
        Called as ``on_message(topic, msg_type, log_time_ns, data)`` for every message of
        a known channel, in file order.
    on_record : callable, optional
        Called with each such MCAP message record (channel id, sequence, log and
        publish times, data), in file order.
    on_block : callable, optional
        Without ``on_message`` and ``on_record`` only: called as
        ``on_block(scan, block)`` with the messages of known channels of each chunk
        (:class:`MessageBlock`), in file order; no per-message object is made.
    progress : callable, optional
        Called as ``progress(progress_base + bytes read, progress_total or file size)``
        after each top-level record.
    progress_base, progress_total : int
        Bytes before this file and in all files of the bag (for ``progress``).

    Returns
    -------
    FileScan
        What was read and why reading stopped.

    Raises
    ------
    BagError
        If the file cannot be opened or does not start with the MCAP magic.

    """
    path = Path(path)
    scan = FileScan(path)
    fast = on_message is None and on_record is None
    try:
        fh = open(path, 'rb')
    except OSError as exc:
        raise BagError(f'cannot open {path}: {exc.strerror}') from None
    with fh:
        scan.size_bytes = os.fstat(fh.fileno()).st_size
        total = progress_total or scan.size_bytes
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file (no MCAP magic at its start)')
        pos = len(MCAP_MAGIC)
        scan.valid_bytes = pos
        while True:
            head = fh.read(9)
            if not head:
                scan.stopped = 'the file ends without a footer'
                break
            if len(head) < 9:
                scan.stopped = f'a record header is cut short at byte {pos}'
                break
            opcode, length = _RECORD_HEAD.unpack(head)
            if pos + 9 + length > scan.size_bytes:
                scan.stopped = (f'a record is cut short at byte {pos} (it needs {length} '
                                f'bytes, {scan.size_bytes - pos - 9} remain)')
                break
            body = fh.read(length)
            try:
                if fast:
                    done = _record_fast(scan, opcode, body, on_block)
                else:
                    done = _record(scan, opcode, body, on_message, on_record)
            except Exception as exc:  # a damaged record: CRC, decompression, layout
                scan.stopped = (f'the record at byte {pos} is damaged '
                                f'({type(exc).__name__}: {exc})')
                break
            pos += 9 + length
            scan.valid_bytes = pos
            if progress is not None:
                progress(progress_base + pos, total)
            if done:
                if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    scan.stopped = 'the footer is not followed by the MCAP magic'
                else:
                    scan.valid_bytes = pos + len(MCAP_MAGIC)
                break
    return scan


def _record(scan: FileScan, opcode: int, body: bytes, on_message: Optional[MessageCallback],
            on_record: Optional[RecordCallback]) -> bool:
    """Apply one top-level record to the scan; return True at the footer."""
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(_stream(body))
        records = breakup_chunk(chunk, validate_crc=True)  # CRC of the uncompressed data
        if scan.chunks == 0:
            scan.compression = chunk.compression
        scan.chunks += 1
        for rec in records:
            _data_record(scan, rec, on_message, on_record)
    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
        stream = _stream(body)
        rec = (Schema.read(stream) if opcode == Opcode.SCHEMA else
               Channel.read(stream) if opcode == Opcode.CHANNEL else
               Message.read(stream, len(body)))
        _data_record(scan, rec, on_message, on_record)
    else:
        return _other_record(scan, opcode, body)
    return False


def _other_record(scan: FileScan, opcode: int, body: bytes) -> bool:
    """Apply a record that is neither a chunk nor a data record; return True at the footer."""
    if opcode == Opcode.HEADER:
        scan.header = Header.read(_stream(body))
    elif opcode == Opcode.METADATA:
        rec = Metadata.read(_stream(body))
        scan.metadata.append((rec.name, dict(rec.metadata)))
    elif opcode == Opcode.ATTACHMENT:
        scan.attachments.append(Attachment.read(_stream(body)))
    elif opcode == Opcode.DATA_END:
        DataEnd.read(_stream(body))
        scan.data_end = True
    elif opcode == Opcode.STATISTICS:
        scan.statistics = Statistics.read(_stream(body))
    elif opcode == Opcode.FOOTER:
        Footer.read(_stream(body))
        scan.footer = True
        return True
    return False  # indexes and summary offsets: rebuilt by a writer, not needed here


def chunk_records(chunk: Chunk) -> bytes:
    """
    Return the uncompressed records of a chunk, checked against its size and CRC.

    Raises
    ------
    ValueError
        If the compression is unknown, or the size or CRC does not match.

    """
    if chunk.compression == 'zstd':
        import zstandard
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == 'lz4':
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == '':
        data = chunk.data
    else:
        raise ValueError(f'unknown chunk compression {chunk.compression!r}')
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f'the chunk holds {len(data)} bytes, its header says '
                         f'{chunk.uncompressed_size}')
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError('the CRC of the uncompressed chunk does not match')
    return bytes(data)


def _record_fast(scan: FileScan, opcode: int, body: bytes,
                 on_block: Optional[BlockCallback]) -> bool:
    """:func:`_record` without per-message objects (see :class:`MessageBlock`)."""
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(_stream(body))
        block = _walk_records(scan, chunk_records(chunk))  # raises before it changes scan
        if scan.chunks == 0:
            scan.compression = chunk.compression
        scan.chunks += 1
        _deliver(scan, block, on_block)
    elif opcode == Opcode.MESSAGE:
        _deliver(scan, _walk_records(scan, _RECORD_HEAD.pack(opcode, len(body)) + body),
                 on_block)
    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
        stream = _stream(body)
        _data_record(scan, Schema.read(stream) if opcode == Opcode.SCHEMA else
                     Channel.read(stream), None, None)
    else:
        return _other_record(scan, opcode, body)
    return False


def _walk_records(scan: FileScan, records: bytes) -> Tuple[MessageBlock, list]:
    """
    Return the messages of a run of records, and its schemas and channels.

    Messages whose channel is not defined before them are left out (orphans, counted
    on delivery).

    Raises
    ------
    ValueError
        If a record overruns the data or a message record is too short.

    """
    unpack = _RECORD_HEAD.unpack_from
    end = len(records)
    starts: List[int] = []
    add = starts.append
    defs: list = []  # (messages before it, Schema or Channel record)
    pos = 0
    while pos < end:
        if pos + 9 > end:
            raise ValueError(f'a record header overruns the chunk at byte {pos}')
        opcode, length = unpack(records, pos)
        nxt = pos + 9 + length
        if nxt > end:
            raise ValueError(f'a record overruns the chunk at byte {pos}')
        if opcode == Opcode.MESSAGE:
            add(pos)
        elif opcode == Opcode.SCHEMA:
            defs.append((len(starts), Schema.read(_stream(records[pos + 9:nxt]))))
        elif opcode == Opcode.CHANNEL:
            defs.append((len(starts), Channel.read(_stream(records[pos + 9:nxt]))))
        pos = nxt
    data = np.frombuffer(records, dtype=np.uint8)
    at = np.asarray(starts, dtype=np.int64)
    length = _take(data, at + 1, '<u8').astype(np.int64)
    if np.any(length < _MESSAGE_HEAD):
        raise ValueError('a message record is shorter than its header')
    block = MessageBlock(data, _take(data, at + 9, '<u2').astype(np.int64),
                         _take(data, at + 15, '<u8').astype(np.int64), at + 9 + _MESSAGE_HEAD,
                         length - _MESSAGE_HEAD)
    return block, defs


def _take(data: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """Return the little-endian values of ``dtype`` that start at the positions ``at``."""
    width = np.dtype(dtype).itemsize
    return np.ascontiguousarray(data[at[:, None] + np.arange(width)]).view(dtype)[:, 0]


def _deliver(scan: FileScan, walked: Tuple[MessageBlock, list],
             on_block: Optional[BlockCallback]) -> None:
    """Apply a walked chunk to the scan (channels, counts, times) and hand it over."""
    block, defs = walked
    known = np.zeros(len(block), dtype=bool)
    for cid in scan.channels:
        known |= block.channel_id == cid
    for before, rec in defs:
        new_channel = isinstance(rec, Channel) and rec.id not in scan.channels
        _data_record(scan, rec, None, None)
        if new_channel:
            known[before:] |= block.channel_id[before:] == rec.id
    scan.orphans += int(np.count_nonzero(~known))
    if not known.all():
        keep = np.flatnonzero(known)
        block = MessageBlock(block.data, block.channel_id[keep], block.log_ns[keep],
                             block.offset[keep], block.size[keep])
    if not len(block):
        return
    for cid in np.flatnonzero(np.bincount(block.channel_id)).tolist():
        times = block.log_ns[block.channel_id == cid]
        lo, hi = int(times.min()), int(times.max())
        scan.counts[cid] = scan.counts.get(cid, 0) + len(times)
        scan.first_ns[cid] = min(lo, scan.first_ns.get(cid, lo))
        scan.last_ns[cid] = max(hi, scan.last_ns.get(cid, hi))
    if on_block is not None:
        on_block(scan, block)


def _data_record(scan: FileScan, rec: object, on_message: Optional[MessageCallback],
                 on_record: Optional[RecordCallback]) -> None:
    if isinstance(rec, Schema):
        scan.schemas.setdefault(rec.id, rec)
    elif isinstance(rec, Channel):
        scan.channels.setdefault(rec.id, rec)
    elif isinstance(rec, Message):
        ch = scan.channels.get(rec.channel_id)
        if ch is None:
            scan.orphans += 1
            return
        cid = rec.channel_id
        scan.counts[cid] = scan.counts.get(cid, 0) + 1
        t = rec.log_time
        if cid not in scan.first_ns or t < scan.first_ns[cid]:
            scan.first_ns[cid] = t
        if cid not in scan.last_ns or t > scan.last_ns[cid]:
            scan.last_ns[cid] = t
        if on_message is not None:
            on_message(ch.topic, scan.schema_name(cid), t, rec.data)
        if on_record is not None:
            on_record(rec)


def _file_index(name: str) -> Tuple[int, str]:
    m = re.search(r'_(\d+)\.mcap$', name)
    return (int(m.group(1)) if m else 0, name)


def bag_files(path: str | os.PathLike) -> List[Path]:
    """
    Return the MCAP files of a bag, in order.

    ``path`` is a bag directory or one ``.mcap`` file. A directory's files are those
    ``metadata.yaml`` lists when it exists and names existing files, else every
    ``*.mcap`` in it, ordered by their ``_<N>`` suffix.

    Raises
    ------
    BagError
        If the path does not exist or holds no MCAP file.

    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag not found: {path}')
    if path.is_file():
        return [path]
    meta = read_metadata(path)
    if meta is not None:
        listed = [path / f for f in meta.get('relative_file_paths') or []]
        if listed and all(f.is_file() for f in listed):
            return listed
    files = sorted((f for f in path.glob('*.mcap') if f.is_file()),
                   key=lambda f: _file_index(f.name))
    if not files:
        raise BagError(f'{path} holds no .mcap file: not a bag')
    return files


def read_metadata(bag_dir: str | os.PathLike) -> Optional[dict]:
    """
    Return the ``rosbag2_bagfile_information`` of a bag's ``metadata.yaml`` (None if absent).

    Raises
    ------
    BagError
        If the file exists but is not valid YAML of that layout.

    """
    path = Path(bag_dir) / 'metadata.yaml'
    if not path.is_file():
        return None
    try:
        with open(path, encoding='utf-8') as fh:
            info = (yaml.load(fh, Loader=YAML_LOADER) or {}).get('rosbag2_bagfile_information')
    except (OSError, yaml.YAMLError, AttributeError) as exc:
        raise BagError(f'cannot read {path}: {exc}') from None
    if not isinstance(info, dict):
        raise BagError(f'{path} has no rosbag2_bagfile_information mapping')
    return info


@dataclass
class BagScan:
    """The scans of every MCAP file of a bag, and its ``metadata.yaml``."""

    path: Path
    files: List[FileScan]
    metadata_yaml: Optional[dict]

    @property
    def complete(self) -> bool:
        """Return True when every file has its footer and ``metadata.yaml`` exists."""
        return self.metadata_yaml is not None and all(f.complete for f in self.files)

    @property
    def messages(self) -> int:
        """Return the number of messages read."""
        return sum(f.messages for f in self.files)

    def custom_data(self) -> Dict[str, str]:
        """Return the run metadata: ``metadata.yaml`` custom_data, else the ``run_info`` record."""
        if self.metadata_yaml is not None and self.metadata_yaml.get('custom_data'):
            return {str(k): str(v) for k, v in self.metadata_yaml['custom_data'].items()}
        for f in self.files:
            for name, data in f.metadata:
                if name == 'run_info':
                    return dict(data)
        return {}

    def topics(self) -> Dict[str, Tuple[str, int, Optional[int], Optional[int]]]:
        """Return ``{topic: (msg_type, count, first_log_ns, last_log_ns)}`` over all files."""
        out: Dict[str, Tuple[str, int, Optional[int], Optional[int]]] = {}
        for f in self.files:
            for cid, ch in f.channels.items():
                mtype, count, first, last = out.get(ch.topic, (f.schema_name(cid), 0, None,
                                                               None))
                n = f.counts.get(cid, 0)
                if n:
                    a, b = f.first_ns[cid], f.last_ns[cid]
                    first = a if first is None else min(first, a)
                    last = b if last is None else max(last, b)
                out[ch.topic] = (mtype, count + n, first, last)
        return out


def scan_bag(path: str | os.PathLike, on_message: Optional[MessageCallback] = None,
             on_block: Optional[BlockCallback] = None,
             progress: Optional[ProgressCallback] = None) -> BagScan:
    """
    Scan every MCAP file of a bag (see :func:`bag_files`, :func:`scan_file`).

    ``progress(bytes read, bytes of all files)`` is called as the files are read.

    Raises
    ------
    BagError
        If the bag is missing, holds no MCAP file or a file is not MCAP.

    """
    path = Path(path)
    files = bag_files(path)
    meta = read_metadata(path) if path.is_dir() else None
    sizes = [f.stat().st_size for f in files]
    scans = []
    for f, base in zip(files, np.cumsum([0] + sizes[:-1]).tolist()):
        scans.append(scan_file(f, on_message, on_block=on_block, progress=progress,
                               progress_base=int(base), progress_total=sum(sizes)))
    return BagScan(path, scans, meta)


def header_stamp_ns(data: bytes) -> int:
    """
    Return ``header.stamp`` (ns) of a CDR message whose first field is a ``std_msgs/Header``.

    Raises
    ------
    ValueError
        If the payload is too short or its encapsulation is not plain CDR.

    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError('not a CDR payload with a header')
    sec, nanosec = struct.unpack_from('<iI' if data[1] else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def decode(data: bytes, msg_type: str) -> object:
    """
    Deserialize a CDR payload into a rosbags message object.

    Like ``Typestore.deserialize_cdr``, but accepts up to :data:`MAX_TRAILING_BYTES`
    trailing bytes (see the module docstring).

    Raises
    ------
    BagError
        If the type is unknown or the payload does not decode.

    """
    store = typestore()
    try:
        return store.deserialize_cdr(data, msg_type)
    except Exception as exc:  # rosbags SerdeError and its lookup errors
        first = exc
    try:
        msgdef = store.get_msgdef(msg_type)
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError('invalid CDR encapsulation')
        func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
        message, pos = func(memoryview(data)[4:], 0, msgdef.cls, store)
        if len(data) - 4 - pos > MAX_TRAILING_BYTES:
            raise ValueError(f'{len(data) - 4 - pos} bytes after the message')
        return message
    except Exception:
        raise BagError(f'cannot decode a {msg_type} message: {first}') from None
