"""MCAP logs with JSON-encoded messages.

Every numeric or boolean field of every JSON channel becomes a source named
``topic.field.subfield`` (write it in braces in a channel map expression when the topic
has slashes: ``{/chassis/wheels.fl_kph}``), timed by the message's log time. Booleans
are flags. Reading walks the file record by record (chunks decompressed one at a time), so a
truncated file gives every complete message before the damage, with a warning. The messages of one channel are
decoded together by pyarrow's JSON reader (per-message :mod:`json` only as a fallback
for damaged or multi-line messages).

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
_U32 = struct.Struct("<I")
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x04, 0x05, 0x06
_MAGIC = b"\x89MCAP0\r\n"


class _Truncated(Exception):
    """A record runs past the end of the data."""


def _chunk_records(buf: bytes, pos: int, channels: dict, datas: dict, times: dict,
                   counter: list) -> None:
    """Channels and messages of a run of records from ``buf[pos:]``, chunks included.

    A tight loop over the records; ``counter[0]`` counts the JSON messages taken.
    Raises :class:`_Truncated` at a record cut short (what came before is kept).
    """
    n = len(buf)
    unpack_head, unpack_msg = _U8_U64.unpack_from, _U16_U32_U64.unpack_from
    while pos + 9 <= n:
        op, ln = unpack_head(buf, pos)
        start, end = pos + 9, pos + 9 + ln
        if end > n:
            raise _Truncated(f"record at byte {pos} is cut short")
        if op == _OP_MESSAGE:
            cid, _seq, log_time = unpack_msg(buf, start)
            d = datas.get(cid)
            if d is not None:
                d.append(buf[start + 22:end])
                times[cid].append(log_time)
                counter[0] += 1
        elif op == _OP_CHUNK:
            _chunk_records(_chunk_payload(buf, start, end), 0, channels, datas, times,
                           counter)
        elif op == _OP_CHANNEL:
            cid, _sid, tl = _U16_U16_U32.unpack_from(buf, start)
            topic = buf[start + 8:start + 8 + tl].decode("utf-8", "replace")
            el = _U32.unpack_from(buf, start + 8 + tl)[0]
            enc = buf[start + 12 + tl:start + 12 + tl + el].decode("utf-8", "replace")
            _add_channel(cid, topic, enc, channels, datas, times)
        pos = end


def _add_channel(cid, topic, enc, channels, datas, times) -> None:
    channels[cid] = (topic, enc)
    if enc == "json":
        datas.setdefault(cid, [])
        times.setdefault(cid, [])


def _chunk_payload(buf: bytes, start: int, end: int) -> bytes:
    """The decompressed records of a Chunk record's content ``buf[start:end]``."""
    size = struct.unpack_from("<Q", buf, start + 16)[0]
    cl = _U32.unpack_from(buf, start + 28)[0]
    compression = buf[start + 32:start + 32 + cl].decode("ascii", "replace")
    rl = struct.unpack_from("<Q", buf, start + 32 + cl)[0]
    data = buf[start + 40 + cl:start + 40 + cl + rl]
    if start + 40 + cl + rl > end:
        raise _Truncated("chunk records run past the chunk")
    if compression == "zstd":
        import zstandard
        return zstandard.decompress(data, size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    if compression:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    return data


def parse_mcap(stream) -> tuple[dict[str, Series], dict[str, Any]]:
    """Sources of the JSON channels of an MCAP stream, and what was skipped.

    The records are walked by :func:`_chunk_records` at the top level and inside each
    chunk (``mcap``'s reader builds a Python object per message and per index entry,
    ~15 µs a message); a record cut short ends the walk with everything before it kept.
    """
    buf = stream.read()
    if not buf.startswith(_MAGIC):
        raise ValueError("bad magic")
    channels: dict[int, tuple[str, str]] = {}
    datas: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    damaged = ""
    counter = [0]
    try:
        _chunk_records(buf, len(_MAGIC), channels, datas, times, counter)
    except Exception as e:  # _Truncated, struct.error, zstd errors, ...
        damaged = (str(e).splitlines() or [""])[0][:100] or type(e).__name__
    if not damaged and (len(buf) < 2 * len(_MAGIC) or not buf.endswith(_MAGIC)):
        damaged = "the file ends without its closing magic"
    n = counter[0]
    series: dict[str, Series] = {}
    bad = 0
    other = sorted({enc for _, enc in channels.values()} - {"json"})
    for cid, ds in datas.items():
        if not ds:
            continue
        topic = channels[cid][0]
        table, keep, nbad = _decode_channel(ds)
        bad += nbad
        t = np.asarray(times[cid], dtype=np.int64)[keep] * 1e-9
        for name, col in zip(table.column_names, table.columns):
            typ = col.type
            if not (pa.types.is_integer(typ) or pa.types.is_floating(typ)
                    or pa.types.is_boolean(typ)):
                continue
            v = col.cast(pa.float64()).to_numpy(zero_copy_only=False)
            series[f"{topic}.{name}"] = Series(np.asarray(v, dtype=np.float64), t,
                                               flag=pa.types.is_boolean(typ))
    return series, {"messages": n, "damaged": damaged, "skipped_bad_messages": bad,
                    "other_encodings": other}


def read_mcap_sources(path: str | Path) -> Sources:
    """Sources of an MCAP file's JSON channels (streaming: a truncated file is salvaged)."""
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
        warnings.warn(f"{p}: skipped {info['skipped_bad_messages']} message(s) that are "
                      "not JSON objects", stacklevel=2)
    if not series:
        extra = (f"; channels encoded as {', '.join(info['other_encodings'])} are not "
                 "read") if info["other_encodings"] else ""
        raise LogFormatError(f"no numeric JSON fields in the MCAP{extra}", path=p)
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


def write_mcap(log, path: str | Path, *, force: bool = False) -> Path:
    """Write ``log`` as MCAP with JSON messages (SI units; flags as JSON booleans)."""
    from mcap.writer import CompressionType, Writer

    from clutchcal.outputs import write_atomic

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="clutchcal")
            chans = []
            for topic, groups in LAYOUT.items():
                present = {g: [n for n in names if n in log.signals]
                           for g, names in groups.items()}
                present = {g: ns for g, ns in present.items() if ns}
                if not present:
                    continue
                schema = {"type": "object", "properties": {
                    g: {"type": "object", "properties": {n: {"type": "number"} for n in ns}}
                    for g, ns in present.items()}}
                sid = w.register_schema(topic.rsplit("/", 1)[-1], "jsonschema",
                                        json.dumps(schema).encode())
                cid = w.register_channel(topic, "json", sid)
                cols = {(g, n): _json_values(n, log.signals[n])
                        for g, ns in present.items() for n in ns}
                chans.append((cid, present, cols))
            stamps = np.round(log.time * 1e9).astype(np.int64).tolist()
            for i, ns in enumerate(stamps):
                for cid, present, cols in chans:
                    msg = {"stamp": log.time[i].item()}
                    for g, names in present.items():
                        msg[g] = {n: cols[(g, n)][i] for n in names}
                    w.add_message(cid, log_time=ns, data=json.dumps(msg).encode(),
                                  publish_time=ns, sequence=i)
            w.finish()

    return write_atomic(path, write, force=force)
