"""MCAP logs with JSON, protobuf or ROS 2 (CDR) messages.

Every numeric or boolean field of every JSON, protobuf or ROS 2 channel becomes a source
named ``topic.field.subfield`` (write it in braces in a channel map expression when the
topic has slashes: ``{/chassis/wheels.fl_kph}``), timed by the message's log time.
Booleans are flags; integers and enums are numbers (a map can still use them as flags:
nonzero is 1). Reading walks the file record by record (chunks decompressed one at a
time), so a truncated file gives every complete message before the damage -- inside a
chunk cut short too -- with a warning. The messages of one JSON channel are decoded
together by pyarrow's JSON reader (per-message :mod:`json` only as a fallback for
damaged or multi-line messages); protobuf and ROS 2 messages by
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
import pyarrow.json as pajson

from clutchcal.errors import LogFormatError
from clutchcal.ingest.csv_parquet import file_sha256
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


def _chunk_records(buf: bytes, pos: int, schemas: dict, channels: dict, datas: dict,
                   times: dict, counter: list) -> None:
    """Schemas, channels and messages of a run of records from ``buf[pos:]``.

    A tight loop over the records, into chunks; ``counter[0]`` counts the messages
    taken (those of channels in a read encoding). Raises :class:`_Truncated` at a
    record cut short (what came before is kept).
    """
    n = len(buf)
    unpack_head, unpack_msg = _U8_U64.unpack_from, _U16_U32_U64.unpack_from
    while pos + 9 <= n:
        op, ln = unpack_head(buf, pos)
        start, end = pos + 9, pos + 9 + ln
        if end > n:
            if op == _OP_CHUNK:  # the messages of a chunk cut short, up to the cut
                try:
                    _chunk_records(_chunk_payload(buf, start, n, partial=True), 0,
                                   schemas, channels, datas, times, counter)
                except Exception:
                    pass
            raise _Truncated(f"record at byte {pos} is cut short")
        if op == _OP_MESSAGE:
            cid, _seq, log_time = unpack_msg(buf, start)
            d = datas.get(cid)
            if d is not None:
                d.append(buf[start + 22:end])
                times[cid].append(log_time)
                counter[0] += 1
        elif op == _OP_CHUNK:
            _chunk_records(_chunk_payload(buf, start, end), 0, schemas, channels, datas,
                           times, counter)
        elif op == _OP_CHANNEL:
            cid, sid, tl = _U16_U16_U32.unpack_from(buf, start)
            topic = buf[start + 8:start + 8 + tl].decode("utf-8", "replace")
            el = _U32.unpack_from(buf, start + 8 + tl)[0]
            enc = buf[start + 12 + tl:start + 12 + tl + el].decode("utf-8", "replace")
            _add_channel(cid, topic, enc, sid, channels, datas, times)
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
            schemas[sid] = (name, enc, buf[p + 4:p + 4 + dl])
        pos = end


def _add_channel(cid, topic, enc, sid, channels, datas, times) -> None:
    channels[cid] = (topic, enc, sid)
    if enc in ENCODINGS:
        datas.setdefault(cid, [])
        times.setdefault(cid, [])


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
        table, keep, nbad = _decode_channel(ds)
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

    The records are walked by :func:`_chunk_records` at the top level and inside each
    chunk (``mcap``'s reader builds a Python object per message and per index entry,
    ~15 µs a message); a record cut short ends the walk with everything before it kept.
    """
    buf = stream.read()
    if not buf.startswith(_MAGIC):
        raise ValueError("bad magic")
    schemas: dict[int, tuple[str, str, bytes]] = {}
    channels: dict[int, tuple[str, str, int]] = {}
    datas: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    damaged = ""
    counter = [0]
    try:
        _chunk_records(buf, len(_MAGIC), schemas, channels, datas, times, counter)
    except Exception as e:  # _Truncated, struct.error, zstd errors, ...
        damaged = (str(e).splitlines() or [""])[0][:100] or type(e).__name__
    if not damaged and (len(buf) < 2 * len(_MAGIC) or not buf.endswith(_MAGIC)):
        damaged = "the file ends without its closing magic"
    n = counter[0]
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
                    "encodings": sorted({channels[c][1] for c, d in datas.items() if d})}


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
