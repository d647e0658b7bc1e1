"""MCAP logs with JSON-encoded messages.

Every numeric or boolean field of every JSON channel becomes a source named
``topic.field.subfield`` (write it in braces in a channel map expression when the topic
has slashes: ``{/chassis/wheels.fl_kph}``), timed by the message's log time. Booleans
are flags. Reading streams the file record by record, so a truncated file gives every
complete message before the damage, with a warning. The messages of one channel are
decoded together by pyarrow's JSON reader (per-message :mod:`json` only as a fallback
for damaged or multi-line messages).

:class:`JsonDecoderFactory` is the decoder factory for ``mcap``'s
``iter_decoded_messages``.
"""

from __future__ import annotations

import json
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
        if any(b"\n" in d for d in datas):
            raise pa.ArrowInvalid("multi-line messages")
        table = pajson.read_json(pa.py_buffer(b"\n".join(datas)),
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


def parse_mcap(stream) -> tuple[dict[str, Series], dict[str, Any]]:
    """Sources of the JSON channels of an MCAP stream, and what was skipped."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, Channel] = {}
    datas: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    damaged = ""
    n = 0
    try:
        for record in StreamReader(stream, validate_crcs=False).records:  # in file order
            if isinstance(record, Message):
                if record.channel_id in datas:
                    datas[record.channel_id].append(record.data)
                    times[record.channel_id].append(record.log_time)
                    n += 1
            elif isinstance(record, Channel):
                channels[record.id] = record
                if record.message_encoding == "json":
                    datas.setdefault(record.id, [])
                    times.setdefault(record.id, [])
    except Exception as e:  # McapError, EOFError, struct.error, zstd errors, ...
        damaged = (str(e).splitlines() or [""])[0][:100] or type(e).__name__
    series: dict[str, Series] = {}
    bad = 0
    other = sorted({c.message_encoding for c in channels.values()} - {"json"})
    for cid, ds in datas.items():
        if not ds:
            continue
        topic = channels[cid].topic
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
        if not head.startswith(b"\x89MCAP"):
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
