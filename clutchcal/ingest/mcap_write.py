"""Writing MCAP: a :class:`~clutchcal.signals.Log` as JSON, protobuf or ROS 2 (CDR)
messages, one topic per :data:`LAYOUT` entry."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from clutchcal.errors import LogFormatError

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
        # an integer field has no NaN: JSON writes null (read back as NaN), the typed
        # encodings 0 (said by write_mcap); cast only the finite values
        ok = np.isfinite(v)
        ints = np.round(np.where(ok, v, 0.0)).astype(np.int64).tolist()
        return ints if ok.all() else [x if k else None for x, k in zip(ints, ok.tolist())]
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
    if encoding != "json":
        for n, vs in cols.items():
            if None in vs:
                warnings.warn(f"{path}: {vs.count(None)} NaN value(s) of {n} written as 0 "
                              f"({encoding} integers have no NaN)", stacklevel=2)
                cols[n] = [0 if x is None else x for x in vs]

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
