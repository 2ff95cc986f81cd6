"""
Rebuild the index of a bag whose recorder was killed (``auv bag reindex``, ROS-free).

A recorder killed without :meth:`BagWriter.close <auv_control.bag.writer.BagWriter.close>`
leaves an MCAP file complete up to its last flushed chunk, with no summary (no chunk
index, no statistics, no footer) and no ``metadata.yaml``; rosbags, ``ros2 bag`` and
seeking MCAP readers cannot open it. :func:`reindex` reads each file sequentially
(:func:`~auv_control.bag.scan.scan_file`, which stops at a truncated or damaged record),
writes every message it could read into a new MCAP file with the same schemas, channels,
metadata records, attachments, times, sequence numbers and chunk compression, plus a
summary, and then writes ``metadata.yaml`` from what was read:

- topics: every channel, with its type, its RIHS01 type hash from the Jazzy typestore
  (empty for a type the typestore does not know), the QoS profiles from the channel's
  ``offered_qos_profiles`` metadata, and the message count;
- ``custom_data``: kept from an existing ``metadata.yaml``; else the MCAP ``run_info``
  metadata record (``auv sim`` bags); else, as the recorder does at close, from the last
  ``/auv/run_info`` message (``mode: launch``, ``model``, ``seed``, ``plant.parameters``);
  plus ``auv_control.reindex``, a line saying what was recovered and lost.

The new file replaces the old one atomically (written to a temporary file, fsynced,
renamed); the old file is kept beside it as ``<file>.orig`` unless ``keep_original`` is
false. Files that already end in a footer are not rewritten unless ``force``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import shutil
from typing import Dict, List, Mapping, Optional, Tuple

from auv_msgs_py.topics import topic
from mcap.writer import CompressionType, Writer
import yaml

from .scan import bag_files, BagScan, decode, FileScan, read_metadata, scan_file
from .writer import BagError, typestore, write_metadata

_COMPRESSION = {'': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}
#: Chunk size of rewritten files (as :class:`~auv_control.bag.writer.BagWriter`).
CHUNK_SIZE_BYTES = 4 * 1024 * 1024


@dataclass
class FileResult:
    """What :func:`reindex` did to one MCAP file."""

    name: str
    rewritten: bool
    messages: int
    lost_bytes: int
    stopped: str
    backup: Optional[str] = None


@dataclass
class ReindexResult:
    """What :func:`reindex` did to a bag."""

    path: Path
    files: List[FileResult] = field(default_factory=list)
    metadata_written: bool = False
    custom_data_source: str = ''

    @property
    def messages(self) -> int:
        """Return the messages the bag holds after reindexing."""
        return sum(f.messages for f in self.files)

    @property
    def changed(self) -> bool:
        """Return True when a file or ``metadata.yaml`` was written."""
        return self.metadata_written or any(f.rewritten for f in self.files)


def run_info_custom_data(text: str) -> Dict[str, str]:
    """
    Return the ``custom_data`` the recorder derives from a ``/auv/run_info`` YAML text.

    ``mode: launch``, ``model`` and ``seed`` when the YAML has them, and
    ``plant.parameters``: the whole text (as ``RecorderNode._store_run_info``).
    """
    try:
        info = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        info = {}
    if not isinstance(info, dict):
        info = {}
    out = {'mode': 'launch'}
    for key in ('model', 'seed'):
        if key in info:
            out[key] = str(info[key])
    out['plant.parameters'] = text
    return out


def _rewrite(scan: FileScan, messages: List[Tuple[int, int, int, int, bytes]],
             target: Path) -> None:
    """Write the scanned records into a new, finished MCAP file at ``target``."""
    header = scan.header
    with open(target, 'wb') as fh:
        writer = Writer(fh, chunk_size=CHUNK_SIZE_BYTES,
                        compression=_COMPRESSION.get(scan.compression, CompressionType.ZSTD))
        writer.start(profile=header.profile if header else 'ros2',
                     library=header.library if header else 'auv_control')
        schema_ids: Dict[int, int] = {}
        for sid, schema in scan.schemas.items():
            schema_ids[sid] = writer.register_schema(schema.name, schema.encoding,
                                                     schema.data)
        channel_ids: Dict[int, int] = {}
        for cid, ch in scan.channels.items():
            channel_ids[cid] = writer.register_channel(
                topic=ch.topic, message_encoding=ch.message_encoding,
                schema_id=schema_ids.get(ch.schema_id, 0), metadata=dict(ch.metadata))
        for name, data in scan.metadata:
            writer.add_metadata(name, data)
        for att in scan.attachments:
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type,
                                  att.data)
        for cid, seq, log_ns, pub_ns, data in messages:
            writer.add_message(channel_id=channel_ids[cid], log_time=log_ns, data=data,
                               publish_time=pub_ns, sequence=seq)
        writer.finish()
        fh.flush()
        os.fsync(fh.fileno())


def _keep(path: Path, backup: Path) -> None:
    """Keep ``path`` as ``backup`` (a hard link, or a copy where links are not possible)."""
    try:
        os.link(path, backup)
    except OSError:
        shutil.copy2(path, backup)


def _collect(path: Path) -> Tuple[FileScan, List[Tuple[int, int, int, int, bytes]]]:
    """Scan a file keeping every message with its channel id, sequence and times."""
    kept: List[Tuple[int, int, int, int, bytes]] = []
    scan = scan_file(path, on_record=lambda r: kept.append(
        (r.channel_id, r.sequence, r.log_time, r.publish_time, r.data)))
    return scan, kept


def _custom_data(bag: Path, scans: List[FileScan], old_meta: Optional[dict],
                 kept: Mapping[Path, List[Tuple[int, int, int, int, bytes]]]
                 ) -> Tuple[Dict[str, str], str]:
    """Return the bag's custom_data and where it came from."""
    if old_meta is not None and old_meta.get('custom_data'):
        return ({str(k): str(v) for k, v in old_meta['custom_data'].items()},
                'the existing metadata.yaml')
    probe = BagScan(bag, scans, None).custom_data()
    if probe:
        return probe, 'the MCAP run_info metadata record'
    run_info = topic('run_info')
    last: Optional[bytes] = None
    for scan in scans:
        ids = {cid for cid, ch in scan.channels.items() if ch.topic == run_info.name}
        for cid, _, _, _, data in kept[scan.path]:
            if cid in ids:
                last = data
    if last is not None:
        try:
            text = decode(last, run_info.msg_type).data  # type: ignore[attr-defined]
        except BagError:
            return {}, ''
        return run_info_custom_data(text), f'the last {run_info.name} message'
    return {}, ''


def reindex(path: str | os.PathLike, force: bool = False, keep_original: bool = True
            ) -> ReindexResult:
    """
    Rebuild the MCAP summaries and ``metadata.yaml`` of a bag (see the module docstring).

    Parameters
    ----------
    path : path
        The bag directory.
    force : bool
        Rewrite files that already end in a footer, and ``metadata.yaml`` even when it
        exists and every file is complete.
    keep_original : bool
        Keep each rewritten file's old version as ``<file>.orig``.

    Returns
    -------
    ReindexResult
        Per file: rewritten or not, messages, bytes lost from a truncated tail.

    Raises
    ------
    BagError
        If the path is not a bag directory, a backup would overwrite an existing file,
        or a file cannot be written.

    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f'bag directory not found: {bag}' if not bag.exists() else
                       f'{bag} is not a bag directory')
    files = bag_files(bag)
    old_meta = read_metadata(bag)
    result = ReindexResult(bag)
    scans: List[FileScan] = []
    kept: Dict[Path, List[Tuple[int, int, int, int, bytes]]] = {}
    for f in files:
        scan, messages = _collect(f)
        scans.append(scan)
        kept[f] = messages
        rewrite = force or not scan.complete
        backup = f.with_name(f.name + '.orig') if rewrite and keep_original else None
        if backup is not None and backup.exists():
            raise BagError(f'{backup} exists (from an earlier reindex): move it away or '
                           'reindex with --no-backup')
        if rewrite:
            tmp = f.with_name(f.name + '.reindex.tmp')
            try:
                _rewrite(scan, messages, tmp)
                if backup is not None:
                    _keep(f, backup)
                os.replace(tmp, f)
            except OSError as exc:
                tmp.unlink(missing_ok=True)
                raise BagError(f'cannot rewrite {f}: {exc.strerror or exc}') from None
        result.files.append(FileResult(f.name, rewrite, scan.messages, scan.lost_bytes,
                                       scan.stopped, str(backup) if backup else None))
    if old_meta is not None and not force and all(s.complete for s in scans):
        return result
    custom, source = _custom_data(bag, scans, old_meta, kept)
    lost = sum(s.lost_bytes for s in scans)
    custom['auv_control.reindex'] = (
        f'auv bag reindex: {sum(s.messages for s in scans)} messages recovered'
        + (f', {lost} bytes of a damaged or truncated tail dropped' if lost else ''))
    store = typestore()
    topics: Dict[str, list] = {}
    times: List[int] = []
    for scan in scans:
        for cid, ch in scan.channels.items():
            mtype = scan.schema_name(cid)
            try:
                thash = store.hash_rihs01(mtype)
            except Exception:  # a type the Jazzy typestore does not know
                thash = ''
            entry = topics.setdefault(ch.topic, [ch.topic, mtype, thash,
                                                 ch.metadata.get('offered_qos_profiles', ''),
                                                 0])
            entry[4] += scan.counts.get(cid, 0)
            if scan.counts.get(cid):
                times += [scan.first_ns[cid], scan.last_ns[cid]]
    write_metadata(bag, [f.name for f in files], [tuple(t) for t in topics.values()],
                   min(times) if times else 0, max(times) if times else 0, custom)
    result.metadata_written = True
    result.custom_data_source = source
    return result
