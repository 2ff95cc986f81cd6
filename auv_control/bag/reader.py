"""
Read bags written by the graph or ``auv sim`` (ROS-free: rosbags deserializes CDR).

Two ways in:

- :func:`read_messages`, :func:`topic_stamps` and :func:`canonical_payloads` go through
  rosbags' ``AnyReader`` (which needs ``metadata.yaml`` and the MCAP summary) and decode
  each message with :func:`~auv_control.bag.scan.decode`, which accepts the trailing
  bytes rclpy leaves after an empty ``float64[]`` (every REMUS ``JointState``);
- :class:`TopicColumns` is the fast path of ``auv analyze``: it takes the raw payloads
  of one topic as offsets into an uncompressed chunk
  (:class:`~auv_control.bag.scan.MessageBlock`) and extracts the header stamps and the
  float64 fields it is asked for with numpy, from the stacked bytes at fixed offsets.

The fast path rests on one property of the graph's messages: all messages of a topic
have the same CDR layout (the same sequence lengths and the same strings, e.g. frame
ids), hence the same size and the same byte offset for every field. :func:`cdr_layout`
walks the message definition over one payload and returns the byte offset of every
primitive field and the *structure* bytes that fix the layout (encapsulation, every
string and sequence length, every string's bytes). :class:`TopicColumns` derives one
layout per payload size from the first payload of that size, verifies it by decoding
that payload with rosbags and comparing every extracted value bit for bit, and then
checks the structure bytes of every other payload of that size against it (one
vectorized comparison). Payloads that fail the check, sizes whose layout does not
verify, and big-endian payloads are decoded one by one with rosbags (the slow path):
the result is the same either way, only the speed differs.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import struct
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype

from .scan import decode, MAX_TRAILING_BYTES
from .writer import BagError, typestore

#: A field of a message: attribute names and sequence/array indices,
#: e.g. ``('pose', 'pose', 'position', 'z')`` or ``('position', 0)``.
FieldPath = Tuple[Union[str, int], ...]
#: ``spec(message) -> [(path, default), ...]``: the float64 fields to extract from a
#: topic's messages (called on one decoded message of each layout; ``default`` is the
#: value when the path does not exist, e.g. an empty sequence; None: required).
FieldSpec = Callable[[Any], Sequence[Tuple[FieldPath, Optional[float]]]]

_PRIMITIVE_BYTES = {'bool': 1, 'byte': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2,
                    'uint16': 2, 'int32': 4, 'uint32': 4, 'int64': 8, 'uint64': 8,
                    'float32': 4, 'float64': 8}
_STAMP_SEC: FieldPath = ('header', 'stamp', 'sec')
_STAMP_NSEC: FieldPath = ('header', 'stamp', 'nanosec')


def read_messages(path: str | Path, topics: Optional[Sequence[str]] = None
                  ) -> Iterator[Tuple[str, int, object]]:
    """
    Yield ``(topic, log_time_ns, message)`` in log-time order (rosbags message objects).

    Raises
    ------
    BagError
        If the bag is missing or cannot be opened, or a message does not decode, with
        the reason.

    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag not found: {path}')
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, log_ns, raw in reader.messages(connections=conns):
                yield conn.topic, log_ns, decode(raw, conn.msgtype)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several error types for a bad bag
        raise BagError(f'cannot read bag {path}: {exc}') from None


def topic_stamps(path: str | Path, topics: Sequence[str]) -> Dict[str, List[int]]:
    """Return ``{topic: [header stamp ns, ...]}`` for stamped topics."""
    out: Dict[str, List[int]] = {t: [] for t in topics}
    for topic, _, msg in read_messages(path, topics):
        stamp = msg.header.stamp  # type: ignore[attr-defined]
        out[topic].append(stamp.sec * 1_000_000_000 + stamp.nanosec)
    return out


def canonical_payloads(path: str | Path, topics: Optional[Sequence[str]] = None
                       ) -> Dict[str, List[bytes]]:
    """
    Return ``{topic: [canonical CDR payload, ...]}`` in log order (determinism checks).

    ``rclpy.serialization.serialize_message`` leaves CDR alignment padding bytes
    uninitialized, so two serializations of equal messages can differ in those bytes
    (and it leaves trailing bytes after an empty ``float64[]``). Each payload is
    therefore decoded (:func:`~auv_control.bag.scan.decode`) and re-encoded with the
    rosbags serializer, which zeroes padding and writes no trailing bytes: equal
    messages give equal canonical payloads, bit for bit in every field.
    """
    store = typestore()
    out: Dict[str, List[bytes]] = {}
    for topic, _, msg in _typed_messages(path, topics):
        name, mtype = topic
        out.setdefault(name, []).append(bytes(store.serialize_cdr(msg, mtype)))
    return out


def _typed_messages(path: str | Path, topics: Optional[Sequence[str]]
                    ) -> Iterator[Tuple[Tuple[str, str], int, object]]:
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag not found: {path}')
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, log_ns, raw in reader.messages(connections=conns):
                yield (conn.topic, conn.msgtype), log_ns, decode(raw, conn.msgtype)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several error types for a bad bag
        raise BagError(f'cannot read bag {path}: {exc}') from None


# --- CDR layouts --------------------------------------------------------------------------
@dataclass(frozen=True)
class CdrLayout:
    """
    Where the fields of one CDR payload are (see the module docstring).

    Attributes
    ----------
    size : int
        Payload bytes (with the 4-byte encapsulation header and trailing bytes).
    fields : dict
        ``{path: (byte offset in the payload, primitive type)}`` of every primitive field,
        array and sequence elements included.
    structure : numpy.ndarray
        Byte positions that fix the layout: the encapsulation kind, every string and
        sequence length, every string's bytes (int64).
    structure_bytes : numpy.ndarray
        The payload's bytes at those positions (uint8).

    """

    size: int
    fields: Dict[FieldPath, Tuple[int, str]]
    structure: np.ndarray
    structure_bytes: np.ndarray


def cdr_layout(data: bytes, msg_type: str) -> CdrLayout:
    """
    Return the layout of one little-endian CDR payload of ``msg_type``.

    Primitives are aligned to their size from the start of the body (after the 4-byte
    encapsulation header), strings and sequence lengths to 4, the elements of an empty
    sequence not at all (as rosbags and rclpy do).

    Raises
    ------
    ValueError
        If the payload is not little-endian CDR, is too short for its own lengths, or
        leaves more than :data:`~auv_control.bag.scan.MAX_TRAILING_BYTES` bytes over.

    """
    if len(data) < 4 or data[0] != 0 or data[1] != 1:
        raise ValueError('not a little-endian CDR payload')
    store = typestore()
    body = memoryview(data)[4:]
    end = len(body)
    fields: Dict[FieldPath, Tuple[int, str]] = {}
    structure: List[int] = [0, 1]
    pos = 0

    def need(n: int) -> None:
        if pos + n > end:
            raise ValueError(f'the payload ends at byte {end + 4}, a field needs '
                             f'{pos + n + 4}')

    def u32() -> int:
        nonlocal pos
        pos = (pos + 3) & -4
        need(4)
        value = int.from_bytes(body[pos:pos + 4], 'little')
        structure.extend(range(pos + 4, pos + 8))
        pos += 4
        return value

    def walk(desc: Tuple[Any, Any], path: FieldPath) -> None:
        nonlocal pos
        node, detail = desc
        if node == Nodetype.BASE:
            typ = detail[0]
            if typ == 'string':
                n = u32()
                need(n)
                structure.extend(range(pos + 4, pos + 4 + n))
                pos += n
                return
            size = _PRIMITIVE_BYTES.get(typ)
            if size is None:
                raise ValueError(f'unsupported field type {typ}')
            pos = (pos + size - 1) & -size
            need(size)
            fields[path] = (pos + 4, typ)
            pos += size
        elif node == Nodetype.NAME:
            for name, sub in store.fielddefs[detail][1]:
                walk(sub, path + (name,))
        elif node == Nodetype.ARRAY:
            sub, count = detail
            for i in range(count):
                walk(sub, path + (i,))
        elif node == Nodetype.SEQUENCE:
            sub = detail[0]
            for i in range(u32()):
                walk(sub, path + (i,))
        else:
            raise ValueError(f'unsupported node type {node}')

    try:
        defs = store.fielddefs[msg_type][1]
    except KeyError:
        raise ValueError(f'unknown message type {msg_type}') from None
    for name, desc in defs:
        walk(desc, (name,))
    if end - pos > MAX_TRAILING_BYTES:
        raise ValueError(f'{end - pos} bytes after the message')
    where = np.asarray(structure, dtype=np.int64)
    return CdrLayout(len(data), fields, where,
                     np.frombuffer(data, dtype=np.uint8)[where].copy())


def value_at(msg: Any, path: FieldPath, default: Optional[float] = None) -> float:
    """
    Return the field at ``path`` of a message object (rosbags' or rclpy's) as a float.

    Raises
    ------
    IndexError
        If a sequence is too short and ``default`` is None.

    """
    obj = msg
    try:
        for p in path:
            obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    except IndexError:
        if default is None:
            raise
        return float(default)
    return float(obj)


def message_row(msg: Any, spec: FieldSpec) -> Tuple[int, List[float]]:
    """Return ``(header stamp ns, [field values])`` of a stamped message object."""
    st = msg.header.stamp
    return (int(st.sec) * 1_000_000_000 + int(st.nanosec),
            [value_at(msg, p, d) for p, d in spec(msg)])


@dataclass
class _Plan:
    """How to read the payloads of one size: the layout and the field byte offsets."""

    layout: CdrLayout
    offsets: np.ndarray  # (k,) byte offsets of the float64 fields, -1 for a default
    defaults: np.ndarray  # (k,) the default where offsets is -1


class TopicColumns:
    """
    The header stamps, log times and chosen float64 fields of one topic's messages.

    Parameters
    ----------
    msg_type : str
        The topic's message type (stamped: its first field is a ``std_msgs/Header``).
    spec : FieldSpec
        The fields to extract, as a function of one decoded message.
    width : int
        How many fields ``spec`` gives (the number of value columns).

    Attributes
    ----------
    fast, slow, failed : int
        Messages read by the vectorized path, decoded one by one, and skipped because
        they did not decode.
    layouts : int
        Layouts derived and verified against rosbags.

    """

    def __init__(self, msg_type: str, spec: FieldSpec, width: int) -> None:
        self.msg_type = msg_type
        self.spec = spec
        self.width = width
        self.fast = self.slow = self.failed = self.layouts = 0
        self._plans: Dict[int, Optional[_Plan]] = {}
        self._parts: List[Tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add_payloads(self, data: np.ndarray, offsets: np.ndarray, sizes: np.ndarray,
                     log_ns: np.ndarray, vectorized: bool = True) -> None:
        """
        Add messages given as payload offsets and sizes into a uint8 buffer.

        Parameters
        ----------
        data : numpy.ndarray
            uint8 buffer holding the payloads.
        offsets, sizes : numpy.ndarray
            Start and length (bytes) of each payload (int64), in arrival order.
        log_ns : numpy.ndarray
            Log time of each message (int64).
        vectorized : bool
            False decodes every payload with rosbags (the reference for the fast path).

        """
        n = len(offsets)
        if not n:
            return
        stamps = np.zeros(n, dtype=np.int64)
        values = np.zeros((n, self.width), dtype=np.float64)
        ok = np.zeros(n, dtype=bool)
        slow: List[int] = []
        if vectorized:
            lo, hi = int(sizes.min()), int(sizes.max())
            for size in ([lo] if lo == hi else np.unique(sizes).tolist()):
                rows = np.arange(n) if lo == hi else np.flatnonzero(sizes == size)
                plan = self._plan(int(size), data, int(offsets[rows[0]]))
                if plan is None:
                    slow.extend(rows.tolist())
                    continue
                base = offsets[rows]
                lay = plan.layout
                good = np.all(data[base[:, None] + lay.structure] == lay.structure_bytes,
                              axis=1)
                slow.extend(rows[~good].tolist())
                rows, base = rows[good], base[good]
                stamps[rows], values[rows] = self._gather(plan, data, base)
                ok[rows] = True
                self.fast += len(rows)
        else:
            slow = list(range(n))
        for i in sorted(slow):
            o, s = int(offsets[i]), int(sizes[i])
            row = self._decode(data[o:o + s].tobytes())
            self.slow += 1
            if row is None:
                self.failed += 1
                continue
            stamps[i], values[i] = row
            ok[i] = True
        self._parts.append((stamps[ok], np.asarray(log_ns, dtype=np.int64)[ok], values[ok]))

    def add_message(self, data: bytes, log_ns: int) -> None:
        """Add one payload (decoded with rosbags)."""
        buf = np.frombuffer(data, dtype=np.uint8)
        self.add_payloads(buf, np.zeros(1, np.int64), np.array([len(data)], np.int64),
                          np.array([log_ns], np.int64), vectorized=False)

    def result(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(stamps ns, log times ns, values (n, width))`` in arrival order."""
        if not self._parts:
            return (np.zeros(0, np.int64), np.zeros(0, np.int64),
                    np.zeros((0, self.width), np.float64))
        return (np.concatenate([p[0] for p in self._parts]),
                np.concatenate([p[1] for p in self._parts]),
                np.concatenate([p[2] for p in self._parts]))

    # -- internals ---------------------------------------------------------------------
    def _decode(self, payload: bytes) -> Optional[Tuple[int, List[float]]]:
        try:
            return message_row(decode(payload, self.msg_type), self.spec)
        except (BagError, ValueError, AttributeError, IndexError, TypeError):
            return None

    @staticmethod
    def _gather(plan: _Plan, data: np.ndarray, base: np.ndarray
                ) -> Tuple[np.ndarray, np.ndarray]:
        lay = plan.layout
        sec_at, nsec_at = lay.fields[_STAMP_SEC][0], lay.fields[_STAMP_NSEC][0]
        four = np.arange(4)
        sec = np.ascontiguousarray(data[base[:, None] + (sec_at + four)]).view('<i4')[:, 0]
        nsec = np.ascontiguousarray(data[base[:, None] + (nsec_at + four)]).view('<u4')[:, 0]
        stamps = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
        k = len(plan.offsets)
        values = np.empty((len(base), k), dtype=np.float64)
        real = plan.offsets >= 0
        if real.any():
            at = base[:, None, None] + plan.offsets[real][None, :, None] + np.arange(8)
            values[:, real] = np.ascontiguousarray(data[at]).view('<f8')[:, :, 0]
        values[:, ~real] = plan.defaults[~real]
        return stamps, values

    def _plan(self, size: int, data: np.ndarray, offset: int) -> Optional[_Plan]:
        """Return the verified plan for payloads of ``size`` bytes (None: decode each)."""
        if size in self._plans:
            return self._plans[size]
        plan: Optional[_Plan] = None
        payload = data[offset:offset + size].tobytes()
        try:
            msg = decode(payload, self.msg_type)
            lay = cdr_layout(payload, self.msg_type)
            wanted = list(self.spec(msg))
            if len(wanted) != self.width:
                raise ValueError('field count')
            if lay.fields.get(_STAMP_SEC, (0, ''))[1] != 'int32' or \
                    lay.fields.get(_STAMP_NSEC, (0, ''))[1] != 'uint32':
                raise ValueError('no header stamp')
            offsets, defaults = [], []
            for path, default in wanted:
                at = lay.fields.get(path)
                if at is not None and at[1] != 'float64':
                    raise ValueError(f'{path} is not float64')
                if at is None and default is None:
                    raise ValueError(f'{path} missing')
                offsets.append(-1 if at is None else at[0])
                defaults.append(0.0 if default is None else default)
            candidate = _Plan(lay, np.asarray(offsets, dtype=np.int64),
                              np.asarray(defaults, dtype=np.float64))
            # verify: every value read at the offsets equals rosbags' decoding, bit for bit
            stamp, row = message_row(msg, self.spec)
            got_stamp, got = self._gather(candidate, data, np.array([offset], np.int64))
            if int(got_stamp[0]) == stamp and all(
                    _same(a, b) for a, b in zip(got[0].tolist(), row)):
                plan = candidate
                self.layouts += 1
        except (BagError, ValueError, AttributeError, IndexError, TypeError, KeyError):
            plan = None
        self._plans[size] = plan
        return plan


def _same(a: float, b: float) -> bool:
    return (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)) or \
        (math.isnan(a) and math.isnan(b))


# --- diagnostic arrays ---------------------------------------------------------------------
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def diagnostic_array(data: bytes) -> Tuple[int, List[Tuple[str, int, str, Dict[str, str]]]]:
    """
    Return ``(stamp ns, [(name, level, message, {key: value}), ...])`` of a payload.

    A direct reader of little-endian ``diagnostic_msgs/msg/DiagnosticArray`` payloads:
    the same result as decoding with rosbags (``test_analyze`` checks it), several
    times faster (its strings are most of the diagnostics' decoding time).

    Raises
    ------
    ValueError
        If the payload is not little-endian CDR or a length runs past its end.

    """
    if len(data) < 12 or data[0] != 0 or data[1] != 1:
        raise ValueError('not a little-endian CDR payload')
    end = len(data)
    u32 = _U32.unpack_from

    def text(pos: int) -> Tuple[str, int]:
        pos += -(pos - 4) & 3
        if pos + 4 > end:
            raise ValueError('a string length runs past the payload')
        (n,) = u32(data, pos)
        stop = pos + 4 + n
        if n < 1 or stop > end or data[stop - 1] != 0:
            raise ValueError('a string runs past the payload')
        return data[pos + 4:stop - 1].decode(), stop

    def count(pos: int) -> Tuple[int, int]:
        pos += -(pos - 4) & 3
        if pos + 4 > end:
            raise ValueError('a sequence length runs past the payload')
        return u32(data, pos)[0], pos + 4

    sec, nsec = _STAMP.unpack_from(data, 4)
    _, pos = text(12)
    statuses = []
    n, pos = count(pos)
    for _ in range(n):
        if pos >= end:
            raise ValueError('a status runs past the payload')
        level = data[pos]
        name, pos = text(pos + 1)
        message, pos = text(pos)
        _, pos = text(pos)
        m, pos = count(pos)
        values = {}
        for _ in range(m):
            key, pos = text(pos)
            values[key], pos = text(pos)
        statuses.append((name, level, message, values))
    if end - pos > MAX_TRAILING_BYTES:
        raise ValueError(f'{end - pos} bytes after the message')
    return sec * 1_000_000_000 + nsec, statuses
