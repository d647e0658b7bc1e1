"""MCAP logs with JSON, protobuf or ROS 2 (CDR) messages.

Every numeric or boolean field of every JSON, protobuf or ROS 2 channel becomes a source
named ``topic.field.subfield`` (write it in braces in a channel map expression when the
topic has slashes: ``{/chassis/wheels.fl_kph}``), timed by the message's log time.
Booleans are flags; integers and enums are numbers (a map can still use them as flags:
nonzero is 1). Reading walks the file record by record (chunks decompressed one at a
time), so a truncated file gives every complete message before the damage -- inside a
chunk cut short too -- with a warning. The messages of one JSON channel are decoded
together by pyarrow's JSON reader; where it fails (fields that change type, damage),
by a vectorized reader of messages that share one template, and last message by
message with :mod:`json`; protobuf and ROS 2 messages by
:mod:`clutchcal.ingest.mcap_typed`. A message that does not decode is skipped and
counted; a channel whose schema cannot be used is named in a warning.

:func:`write_mcap` writes the same layout in any of the three encodings.
:class:`JsonDecoderFactory` is the decoder factory for ``mcap``'s
``iter_decoded_messages``.
"""

from __future__ import annotations

import json
import struct
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pajson

from clutchcal.errors import LogFormatError, first_line
from clutchcal.ingest.canonical import file_sha256
from clutchcal.ingest.mcap_typed import (Columns, SchemaError, decode_protobuf,
                                         decode_ros2)
from clutchcal.ingest.sources import Series, Sources

try:  # the mcap package's interface for decoders
    from mcap.decoder import DecoderFactory as _Base
except ImportError:  # pragma: no cover
    _Base = object


class JsonDecoderFactory(_Base):
    """Decodes ``json`` message encodings (any schema) with :func:`json.loads`."""

    def decoder_for(self, message_encoding: str, schema: Any
                    ) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return json.loads


def _flatten(table: pa.Table) -> pa.Table:
    while any(pa.types.is_struct(c.type) for c in table.columns):
        table = table.flatten()
    return table


#: byte classes of JSON: 0 part of a value token (outside strings), 1 structure or
#: whitespace, 2 a quote
_CLASS = np.zeros(256, dtype=np.uint8)
_CLASS[np.frombuffer(b'{}[],: \t\r\n', dtype=np.uint8)] = 1
_CLASS[ord('"')] = 2


def _json_leaves(obj: Any, prefix: str, out: list) -> None:
    """For each scalar token of ``obj`` in document order: its field path, or None
    (inside an array, or a string: not a source)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(v, dict):
                _json_leaves(v, f"{prefix}{k}." if prefix is not None else None, out)
            elif isinstance(v, list):
                _json_leaves(v, None, out)
            else:
                _json_leaves(v, f"{prefix}{k}" if prefix is not None else None, out)
    elif isinstance(obj, list):
        for v in obj:
            _json_leaves(v, None, out)
    elif not isinstance(obj, str):
        out.append(prefix)


def decode_json_template(datas: list[bytes]) -> Columns | None:
    """Columns of JSON messages that all share one template, vectorized; else None.

    Machine-written JSON repeats one skeleton -- the same keys, strings, punctuation and
    spacing -- with only the numbers and literals changing. The payloads are joined,
    string bytes masked (no escapes allowed), and the remaining runs of non-structural
    bytes are the value tokens; when every message has the first one's skeleton, token
    ``j`` of every message is field ``j`` of the first message (parsed with
    :func:`json.loads` for the names), and all numbers are parsed at once by Arrow's
    string-to-float cast. Anything else (a changing string, a missing key, a damaged
    message) returns None for the general reader.
    """
    n = len(datas)
    joined = b"\n".join(datas)
    if not n or b"\\" in joined:
        return None
    try:
        first = json.loads(datas[0])
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(first, dict):
        return None
    paths: list[str | None] = []
    _json_leaves(first, "", paths)
    k = len(paths)
    b = np.frombuffer(joined, dtype=np.uint8)
    cls = _CLASS[b]  # 0 value byte, 1 structure, 2 quote
    quote = cls == 2
    tok = (cls == 0) & ((np.cumsum(quote, dtype=np.uint8) & 1) == 0)
    skeleton = np.concatenate([b[~tok], np.array([10], dtype=np.uint8)])
    if skeleton.shape[0] % n:
        return None
    skel = skeleton.reshape(n, skeleton.shape[0] // n)
    if not (skel == skel[0]).all():
        return None
    edges = np.flatnonzero(np.diff(tok.view(np.int8))) + 1  # messages start and end
    starts, ends = edges[0::2], edges[1::2]  # with structure, so edges alternate
    if starts.shape[0] != n * k or ends.shape[0] != n * k:
        return None
    if k == 0:
        return Columns({}, frozenset(), np.arange(n), 0)
    lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
    msg_start = np.concatenate([[0], np.cumsum(lengths + 1)[:-1]])
    owner = np.searchsorted(msg_start, starts[::k], side="right") - 1
    if not np.array_equal(owner, np.arange(n)) or \
            np.any(np.searchsorted(msg_start, ends[k - 1::k] - 1, side="right") - 1
                   != owner):
        return None
    c0 = b[starts]
    tlen = ends - starts
    is_t, is_f, is_n = c0 == ord("t"), c0 == ord("f"), c0 == ord("n")
    lit = is_t | is_f | is_n
    if np.any(is_t & (tlen != 4)) or np.any(is_f & (tlen != 5)) or \
            np.any(is_n & (tlen != 4)):
        return None
    vals = np.full(n * k, np.nan)
    vals[is_t] = 1.0
    vals[is_f] = 0.0
    if tlen.sum() >= 2**31:
        return None
    offsets = np.concatenate([[0], np.cumsum(tlen)]).astype(np.int32)
    arr = pa.StringArray.from_buffers(n * k, pa.py_buffer(offsets), pa.py_buffer(b[tok]))
    num = np.flatnonzero(~lit)
    try:
        if num.shape[0] == n * k:
            vals = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        elif num.shape[0]:
            vals[num] = pc.cast(arr.take(pa.array(num)), pa.float64()).to_numpy(
                zero_copy_only=False)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    vals = vals.reshape(n, k)
    kinds = (is_t | is_f).reshape(n, k)
    values, flags = {}, set()
    for j, pth in enumerate(paths):
        if pth is None or is_n.reshape(n, k)[:, j].all():
            continue
        values[pth] = np.ascontiguousarray(vals[:, j])
        if kinds[:, j].all():
            flags.add(pth)
    return Columns(values, frozenset(flags), np.arange(n), 0)


def _read_json_bulk(datas: list[bytes]) -> pa.Table | None:
    """A flat table of one-line JSON messages by Arrow's reader, or None."""
    try:
        joined = b"\n".join(datas)
        if joined.count(b"\n") != len(datas) - 1:
            return None
        table = pajson.read_json(pa.py_buffer(joined),
                                 read_options=pajson.ReadOptions(block_size=1 << 24))
        return _flatten(table) if table.num_rows == len(datas) else None
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
        return None


def _decode_channel(datas: list[bytes]) -> tuple[pa.Table, np.ndarray, int]:
    """A flat table of a channel's JSON messages, the rows kept, how many were bad."""
    try:
        joined = b"\n".join(datas)
        if joined.count(b"\n") != len(datas) - 1:
            raise pa.ArrowInvalid("multi-line messages")
        table = pajson.read_json(pa.py_buffer(joined),
                                 read_options=pajson.ReadOptions(block_size=1 << 24))
        if table.num_rows == len(datas):
            return _flatten(table), np.arange(len(datas)), 0
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
        pass
    rows, keep = [], []
    for i, d in enumerate(datas):
        try:
            obj = json.loads(d)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(obj, dict):
            rows.append(obj)
            keep.append(i)
    try:
        table = pa.Table.from_pylist(rows) if rows else pa.table({})
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # fields that change type: per field
        table = pa.table({})
    return _flatten(table), np.asarray(keep, dtype=np.int64), len(datas) - len(rows)


_U16_U32_U64 = struct.Struct("<HIQ")
_U8_U64 = struct.Struct("<BQ")
_U16_U16_U32 = struct.Struct("<HHI")
_U16_U32 = struct.Struct("<HI")
_U32 = struct.Struct("<I")
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_MAGIC = b"\x89MCAP0\r\n"

#: message encodings read: JSON, protobuf, ROS 2 CDR
ENCODINGS = ("json", "protobuf", "cdr")


class _Truncated(Exception):
    """A record runs past the end of the data."""


_OP_MESSAGE_INDEX = 0x07


class _State:
    """What a walk over MCAP records has found so far.

    Attributes
    ----------
    schemas : schema id -> (name, encoding, data)
    channels : channel id -> (topic, message encoding, schema id)
    datas, times : channel id -> payloads and log times [ns] (channels of read
        encodings only)
    messages : messages taken
    indexed_chunks, walked_chunks : chunks read through their message indexes
        (vectorized) and record by record
    """

    def __init__(self) -> None:
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, tuple[str, str, int]] = {}
        self.datas: dict[int, list[bytes]] = {}
        self.times: dict[int, list[int]] = {}
        self.messages = 0
        self.indexed_chunks = 0
        self.walked_chunks = 0


def _walk(st: _State, buf: bytes, pos: int, stop: int, *, top: bool = False) -> None:
    """Schemas, channels and messages of the records in ``buf[pos:stop]``.

    A tight loop over the records. At the top level (``top``) a chunk is read when its
    message indexes have followed it: through them, vectorized (:func:`_indexed_chunk`),
    else record by record. Raises :class:`_Truncated` at a record cut short (what came
    before is kept, and the complete messages of a chunk cut short).
    """
    unpack_head, unpack_msg = _U8_U64.unpack_from, _U16_U32_U64.unpack_from
    datas, times = st.datas, st.times
    pending = None  # a top-level chunk (start, end) and its message index records
    taken = 0
    try:
        while pos + 9 <= stop:
            op, ln = unpack_head(buf, pos)
            start, end = pos + 9, pos + 9 + ln
            if end > stop:
                if pending is not None:
                    _read_chunk(st, buf, pending, indexed=False)
                    pending = None
                if op == _OP_CHUNK:  # the messages of a chunk cut short, up to the cut
                    try:
                        recs = _chunk_payload(buf, start, stop, partial=True)
                        _walk(st, recs, 0, len(recs))
                    except Exception:
                        pass
                raise _Truncated(f"record at byte {pos} is cut short")
            if pending is not None:
                if op == _OP_MESSAGE_INDEX:
                    pending[2].append((start, end))
                    pos = end
                    continue
                _read_chunk(st, buf, pending, indexed=True)
                pending = None
            if op == _OP_MESSAGE:
                cid, _seq, log_time = unpack_msg(buf, start)
                d = datas.get(cid)
                if d is not None:
                    d.append(buf[start + 22:end])
                    times[cid].append(log_time)
                    taken += 1
            elif op == _OP_CHUNK:
                if top:
                    pending = (start, end, [])
                else:  # pragma: no cover - chunks do not nest
                    recs = _chunk_payload(buf, start, end)
                    _walk(st, recs, 0, len(recs))
            elif op == _OP_CHANNEL:
                cid, sid, tl = _U16_U16_U32.unpack_from(buf, start)
                topic = buf[start + 8:start + 8 + tl].decode("utf-8", "replace")
                el = _U32.unpack_from(buf, start + 8 + tl)[0]
                enc = buf[start + 12 + tl:start + 12 + tl + el].decode("utf-8", "replace")
                _add_channel(st, cid, topic, enc, sid)
            elif op == _OP_SCHEMA:
                sid, nl = _U16_U32.unpack_from(buf, start)
                name = buf[start + 6:start + 6 + nl].decode("utf-8", "replace")
                p = start + 6 + nl
                el = _U32.unpack_from(buf, p)[0]
                enc = buf[p + 4:p + 4 + el].decode("utf-8", "replace")
                p += 4 + el
                dl = _U32.unpack_from(buf, p)[0]
                if p + 4 + dl > end:
                    raise _Truncated(f"schema record at byte {pos} is inconsistent")
                st.schemas[sid] = (name, enc, buf[p + 4:p + 4 + dl])
            pos = end
        if pending is not None:  # the file ends: its indexes may be cut, walk it
            _read_chunk(st, buf, pending, indexed=False)
    finally:
        st.messages += taken


def _read_chunk(st: _State, buf: bytes, chunk: tuple, *, indexed: bool) -> None:
    start, end, index = chunk
    recs = _chunk_payload(buf, start, end)
    if indexed and index and _indexed_chunk(st, buf, recs, index):
        st.indexed_chunks += 1
        return
    st.walked_chunks += 1
    _walk(st, recs, 0, len(recs))


def _gather_u64(r: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at the byte offsets ``at`` of ``r``."""
    return np.ascontiguousarray(r[at[:, None] + np.arange(8)]).view("<u8")[:, 0]


def _indexed_chunk(st: _State, buf: bytes, recs: bytes, index: list) -> bool:
    """Read a chunk's messages through its MessageIndex records, vectorized.

    Every index entry is checked against the record it points to (opcode, channel,
    bounds, no overlap); the bytes between the indexed messages are walked record by
    record and must hold no message of a read channel. False (nothing changed): the
    indexes do not describe the chunk, walk it instead.
    """
    offs, cids = [], []
    for a, b in index:
        cid, rl = _U16_U32.unpack_from(buf, a)
        if rl % 16 or a + 6 + rl > b:
            return False
        e = np.frombuffer(buf, dtype="<u8", count=rl // 8, offset=a + 6)
        offs.append(e[1::2])
        cids.append(np.full(rl // 16, cid, dtype=np.int64))
    off = np.concatenate(offs).astype(np.int64)
    cid = np.concatenate(cids)
    n = len(recs)
    if off.shape[0] == 0 or off.min() < 0 or off.max() + 31 > n:
        return False
    order = np.argsort(off, kind="stable")
    off, cid = off[order], cid[order]
    r = np.frombuffer(recs, dtype=np.uint8)
    ln = _gather_u64(r, off + 1).astype(np.int64)
    ends = off + 9 + ln
    if (np.any(r[off] != _OP_MESSAGE) or np.any(ln < 22) or ends[-1] > n
            or np.any(ends[:-1] > off[1:])
            or np.any((r[off + 9].astype(np.int64) | (r[off + 10].astype(np.int64) << 8))
                      != cid)):
        return False
    # the records between indexed messages (schemas, channels, other records)
    gap_a = np.concatenate([[0], ends])
    gap_b = np.concatenate([off, [n]])
    tmp = _State()
    tmp.schemas, tmp.channels = dict(st.schemas), dict(st.channels)
    tmp.datas = {c: [] for c in st.datas}
    tmp.times = {c: [] for c in st.datas}
    try:
        for a, b in zip(gap_a[gap_b > gap_a].tolist(), gap_b[gap_b > gap_a].tolist()):
            _walk(tmp, recs, a, b)
    except Exception:
        return False
    if tmp.messages:  # messages the indexes do not list
        return False
    st.schemas.update(tmp.schemas)
    st.channels.update(tmp.channels)
    for c in tmp.datas:
        st.datas.setdefault(c, [])
        st.times.setdefault(c, [])
    t = _gather_u64(r, off + 15)
    for c in np.unique(cid).tolist():
        d = st.datas.get(c)
        if d is None:
            continue
        sel = np.flatnonzero(cid == c)
        a, b = (off[sel] + 31).tolist(), ends[sel].tolist()
        d.extend([recs[i:j] for i, j in zip(a, b)])
        st.times[c].extend(t[sel].tolist())
        st.messages += sel.shape[0]
    return True


def _add_channel(st: _State, cid, topic, enc, sid) -> None:
    st.channels[cid] = (topic, enc, sid)
    if enc in ENCODINGS:
        st.datas.setdefault(cid, [])
        st.times.setdefault(cid, [])


def _chunk_payload(buf: bytes, start: int, end: int, *, partial: bool = False) -> bytes:
    """The decompressed records of a Chunk record's content ``buf[start:end]``.

    ``partial``: the chunk is cut short at ``end``; decompress what is there (the
    records after the cut are lost, those before it are kept).
    """
    size = struct.unpack_from("<Q", buf, start + 16)[0]
    cl = _U32.unpack_from(buf, start + 28)[0]
    compression = buf[start + 32:start + 32 + cl].decode("ascii", "replace")
    rl = struct.unpack_from("<Q", buf, start + 32 + cl)[0]
    data = buf[start + 40 + cl:min(start + 40 + cl + rl, end)]
    if start + 40 + cl + rl > end and not partial:
        raise _Truncated("chunk records run past the chunk")
    if compression == "zstd":
        import zstandard
        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        return zstandard.decompress(data, size)
    if compression == "lz4":
        import lz4.frame
        if partial:
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        return lz4.frame.decompress(data)
    if compression:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    return data


def _decode(enc: str, ds: list[bytes], schema) -> Columns:
    """Columns of one channel's payloads in message encoding ``enc``."""
    if enc == "json":
        table = _read_json_bulk(ds)  # Arrow's multithreaded reader first
        if table is None:  # then one template, vectorized; then message by message
            cols = decode_json_template(ds)
            if cols is not None:
                return cols
            table, keep, nbad = _decode_channel(ds)
        else:
            keep, nbad = np.arange(len(ds)), 0
        values, flags = {}, set()
        for name, col in zip(table.column_names, table.columns):
            typ = col.type
            if not (pa.types.is_integer(typ) or pa.types.is_floating(typ)
                    or pa.types.is_boolean(typ)):
                continue
            values[name] = np.asarray(col.cast(pa.float64()).to_numpy(
                zero_copy_only=False), dtype=np.float64)
            if pa.types.is_boolean(typ):
                flags.add(name)
        return Columns(values, frozenset(flags), keep, nbad)
    if schema is None:
        raise SchemaError("the channel's schema is missing")
    sname, senc, sdata = schema
    if enc == "protobuf":
        if senc != "protobuf":
            raise SchemaError(f"schema encoding {senc!r} for protobuf messages")
        return decode_protobuf(ds, 0, sname, sdata)
    if senc != "ros2msg":
        raise SchemaError(f"schema encoding {senc!r} for CDR messages "
                          "(ros2msg is read; ros2idl is not)")
    return decode_ros2(ds, 0, sname, sdata)


def parse_mcap(stream) -> tuple[dict[str, Series], dict[str, Any]]:
    """Sources of the JSON, protobuf and ROS 2 channels of an MCAP stream, and what
    was skipped.

    The records are walked by :func:`_walk` at the top level; a chunk is read through
    its message indexes, vectorized, where they describe it, else record by record
    (``mcap``'s reader builds a Python object per message and per index entry, ~15 µs a
    message); a record cut short ends the walk with everything before it kept.
    """
    buf = stream.read()
    if not buf.startswith(_MAGIC):
        raise ValueError("bad magic")
    st = _State()
    damaged = ""
    try:
        _walk(st, buf, len(_MAGIC), len(buf), top=True)
    except Exception as e:  # _Truncated, struct.error, zstd errors, ...
        damaged = first_line(e)
    if not damaged and (len(buf) < 2 * len(_MAGIC) or not buf.endswith(_MAGIC)):
        damaged = "the file ends without its closing magic"
    n = st.messages
    schemas, channels, datas, times = st.schemas, st.channels, st.datas, st.times
    series: dict[str, Series] = {}
    bad = 0
    schema_errors: dict[str, str] = {}
    other = sorted({enc for _, enc, _ in channels.values()} - set(ENCODINGS))
    for cid, ds in datas.items():
        if not ds:
            continue
        topic, enc, sid = channels[cid]
        try:
            cols = _decode(enc, ds, schemas.get(sid))
        except SchemaError as e:
            schema_errors[topic] = str(e)
            continue
        bad += cols.bad
        t = np.asarray(times[cid], dtype=np.int64)[cols.keep] * 1e-9
        for name, v in cols.values.items():
            series[f"{topic}.{name}"] = Series(v, t, flag=name in cols.flags)
    return series, {"messages": n, "damaged": damaged, "skipped_bad_messages": bad,
                    "other_encodings": other, "schema_errors": schema_errors,
                    "encodings": sorted({channels[c][1] for c, d in datas.items() if d}),
                    "chunks": {"indexed": st.indexed_chunks, "walked": st.walked_chunks}}


def read_mcap_sources(path: str | Path) -> Sources:
    """Sources of an MCAP file's JSON, protobuf and ROS 2 channels (streaming: a
    truncated file is salvaged)."""
    p = Path(path)
    with open(p, "rb") as f:
        head = f.read(8)
        if not head.startswith(_MAGIC):
            raise LogFormatError("not an MCAP file (bad magic)", path=p)
        f.seek(0)
        series, info = parse_mcap(f)
    if info["damaged"]:
        warnings.warn(f"{p}: the file is damaged or truncated ({info['damaged']}); read "
                      f"the {info['messages']} complete message(s) before it",
                      stacklevel=2)
    if info["skipped_bad_messages"]:
        warnings.warn(f"{p}: skipped {info['skipped_bad_messages']} message(s) that "
                      "could not be decoded", stacklevel=2)
    for topic, err in info["schema_errors"].items():
        warnings.warn(f"{p}: channel {topic} is not read: {err}", stacklevel=2)
    if not series:
        extra = (f"; channels encoded as {', '.join(info['other_encodings'])} are not "
                 "read") if info["other_encodings"] else ""
        if info["schema_errors"]:
            extra += f"; {len(info['schema_errors'])} channel(s) with unusable schemas"
        raise LogFormatError(f"no numeric fields in the MCAP's JSON, protobuf or ROS 2 "
                             f"messages{extra}", path=p)
    meta = {"format": "mcap", "sha256": file_sha256(p), **{k: v for k, v in info.items()
                                                          if v}}
    return Sources(series, str(p), meta)


# -- writing --------------------------------------------------------------------------

#: topic -> {group: [canonical names]}: how a log is laid out in MCAP
LAYOUT = {
    "/clutchcal/powertrain": {
        "engine": ["engine_speed", "engine_torque_nominal", "throttle"],
        "motor": ["motor_speed", "motor_torque"],
        "transmission": ["input_shaft1_speed", "input_shaft2_speed", "gear",
                         "clutch1_engaged", "clutch2_engaged"],
        "engine_clutch": ["clutch_torque_nominal", "engine_clutch_state"]},
    "/clutchcal/chassis": {
        "wheels": ["wheel_speed", "vehicle_speed"],
        "brakes": ["brake_active", "abs_active", "tcs_active", "brake_pedal"],
        "road": ["road_grade"], "battery": ["soc"]},
    "/clutchcal/bench": {"torque": ["flywheel_torque_raw", "clutch_torque_true"]},
}


def _json_values(name: str, v: np.ndarray) -> list:
    from clutchcal.signals import FLAG, SIGNALS

    kind = SIGNALS[name].kind if name in SIGNALS else ""
    if kind == FLAG:
        return (v != 0).tolist()
    if name in ("gear", "engine_clutch_state"):
        return np.round(v).astype(np.int64).tolist()
    return [float(x) for x in v.tolist()]


def _groups(log) -> list[tuple[str, dict[str, list[str]]]]:
    """(topic, {group: [canonical names present]}) of the LAYOUT, empty ones left out."""
    out = []
    for topic, groups in LAYOUT.items():
        present = {g: [n for n in names if n in log.signals] for g, names in groups.items()}
        present = {g: ns for g, ns in present.items() if ns}
        if present:
            out.append((topic, present))
    return out


def _kind(name: str) -> str:
    from clutchcal.signals import FLAG, SIGNALS

    if name in SIGNALS and SIGNALS[name].kind == FLAG:
        return "bool"
    return "int" if name in ("gear", "engine_clutch_state") else "double"


#: the message encodings :func:`write_mcap` writes
WRITE_ENCODINGS = ("json", "protobuf", "ros2")


def write_mcap(log, path: str | Path, *, force: bool = False,
               encoding: str = "json") -> Path:
    """Write ``log`` as MCAP (SI units; flags as booleans, gear and clutch state as
    integers), one topic per :data:`LAYOUT` entry with one nested group per subsystem.

    Parameters
    ----------
    encoding
        ``"json"`` (JSON Schema), ``"protobuf"`` (a ``FileDescriptorSet`` built at
        run time, type ``clutchcal.Powertrain`` ...) or ``"ros2"`` (CDR with ``ros2msg``
        definitions ``clutchcal_msgs/msg/Powertrain`` ...). All three give the same
        ``topic.group.signal`` sources.
    """
    from mcap.writer import CompressionType, Writer

    from clutchcal.outputs import write_atomic

    if encoding not in WRITE_ENCODINGS:
        raise LogFormatError(f"unknown MCAP message encoding {encoding!r}", path=path,
                             hint="use " + ", ".join(WRITE_ENCODINGS))
    layout = _groups(log)
    stamps = np.round(log.time * 1e9).astype(np.int64).tolist()
    times = log.time.tolist()
    cols = {n: _json_values(n, log.signals[n]) for _, present in layout
            for ns in present.values() for n in ns}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            if encoding == "ros2":
                from mcap_ros2.writer import Writer as Ros2Writer

                from clutchcal.ingest.mcap_typed import ros2_msgdef

                w = Ros2Writer(f, compression=CompressionType.ZSTD)
                chans = []
                for topic, present in layout:
                    name, text = ros2_msgdef(topic, {g: [(n, _kind(n)) for n in ns]
                                                     for g, ns in present.items()})
                    chans.append((topic, w.register_msgdef(name, text), present))
                for i, ns in enumerate(stamps):  # time order across topics
                    for topic, schema, present in chans:
                        msg = {"stamp": times[i]}
                        for g, names in present.items():
                            msg[g] = {n: cols[n][i] for n in names}
                        w.write_message(topic, schema, msg, log_time=ns,
                                        publish_time=ns, sequence=i)
                w.finish()
                return
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="clutchcal")
            chans = []
            for topic, present in layout:
                if encoding == "protobuf":
                    from clutchcal.ingest.mcap_typed import protobuf_schema

                    name, fds, cls = protobuf_schema(
                        topic, {g: [(n, _kind(n)) for n in ns]
                                for g, ns in present.items()})
                    sid = w.register_schema(name, "protobuf", fds)
                    cid = w.register_channel(topic, "protobuf", sid)
                else:
                    cls = None
                    schema = {"type": "object", "properties": {
                        g: {"type": "object", "properties": {n: {"type": "number"}
                                                             for n in ns}}
                        for g, ns in present.items()}}
                    sid = w.register_schema(topic.rsplit("/", 1)[-1], "jsonschema",
                                            json.dumps(schema).encode())
                    cid = w.register_channel(topic, "json", sid)
                chans.append((cid, present, cls))
            for i, ns in enumerate(stamps):
                for cid, present, cls in chans:
                    msg = {"stamp": times[i]}
                    for g, names in present.items():
                        msg[g] = {n: cols[n][i] for n in names}
                    data = json.dumps(msg).encode() if cls is None else \
                        cls(**msg).SerializeToString()
                    w.add_message(cid, log_time=ns, data=data, publish_time=ns,
                                  sequence=i)
            w.finish()

    return write_atomic(path, write, force=force)
