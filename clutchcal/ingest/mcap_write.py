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
    integers), one topic per :data:`LAYOUT` entry with one nested group per subsystem,
    one message per delivery: a topic's signals with different delivery instants
    (:attr:`~clutchcal.signals.Log.updates`) go on channels of their own, each timed
    by its signals' instants (:mod:`clutchcal.ingest.deliveries`).

    Parameters
    ----------
    encoding
        ``"json"`` (JSON Schema), ``"protobuf"`` (a ``FileDescriptorSet`` built at
        run time, type ``clutchcal.Powertrain`` ...) or ``"ros2"`` (CDR with ``ros2msg``
        definitions ``clutchcal_msgs/msg/Powertrain`` ...). All three give the same
        ``topic.group.signal`` sources.
    """
    from mcap.writer import CompressionType, Writer

    from clutchcal.ingest.deliveries import instant_groups
    from clutchcal.outputs import write_atomic

    if encoding not in WRITE_ENCODINGS:
        raise LogFormatError(f"unknown MCAP message encoding {encoding!r}", path=path,
                             hint="use " + ", ".join(WRITE_ENCODINGS))
    layout = _groups(log)
    cols = {n: np.asarray(log.signals[n]) for _, present in layout
            for ns in present.values() for n in ns}
    for n, v in cols.items():
        if encoding != "json" and _kind(n) == "int" and not np.isfinite(v).all():
            warnings.warn(f"{path}: {int((~np.isfinite(v)).sum())} NaN value(s) of {n} "
                          f"written as 0 ({encoding} integers have no NaN)", stacklevel=2)
    # one channel per set of signals of a topic delivered at the same instants: a
    # message per delivery (several channels on one topic are merged on reading)
    chans = []   # (topic, {group: [names]}, instants, sample indices)
    for topic, present in layout:
        names = [n for ns in present.values() for n in ns]
        for members, inst, rows in instant_groups(log, names):
            part = {g: [n for n in ns if n in members] for g, ns in present.items()}
            chans.append((topic, {g: ns for g, ns in part.items() if ns}, inst, rows))
    if chans:
        k = np.concatenate([np.full(c[2].shape[0], j) for j, c in enumerate(chans)])
        at = np.concatenate([np.arange(c[2].shape[0]) for c in chans])
        tt = np.concatenate([c[2] for c in chans])
        order = np.lexsort((k, tt))        # time order across channels
        k, at = k[order].tolist(), at[order].tolist()
    else:
        k = at = []
    vals = []    # per channel: per group, per name, the values of its messages
    for _, present, inst, rows in chans:
        vals.append({g: {n: _json_values(n, cols[n][rows]) for n in ns}
                     for g, ns in present.items()})
    if encoding != "json":
        for vs in vals:
            for g in vs.values():
                for n, xs in g.items():
                    g[n] = [0 if x is None else x for x in xs]
    stamps = [np.round(c[2] * 1e9).astype(np.int64).tolist() for c in chans]
    times = [c[2].tolist() for c in chans]

    def message(j: int, i: int) -> dict:
        msg = {"stamp": times[j][i]}
        for g, names in vals[j].items():
            msg[g] = {n: xs[i] for n, xs in names.items()}
        return msg

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="ros2" if encoding == "ros2" else "", library="clutchcal")
            enc = []
            for j, (topic, present, _, _) in enumerate(chans):
                fields = {g: [(n, _kind(n)) for n in ns] for g, ns in present.items()}
                suffix = "" if j == 0 or chans[j - 1][0] != topic else f"_{j}"
                if encoding == "ros2":
                    # (mcap_ros2's writer makes one channel per topic: several channels
                    # of one topic are registered here, encoded by its CDR serializer)
                    from mcap_ros2._dynamic import serialize_dynamic

                    from clutchcal.ingest.mcap_typed import ros2_msgdef

                    name, text = ros2_msgdef(topic + suffix, fields)
                    sid = w.register_schema(name, "ros2msg", text.encode())
                    cid = w.register_channel(topic, "cdr", sid)
                    encoder = serialize_dynamic(name, text)[name]
                    enc.append((cid, encoder))
                elif encoding == "protobuf":
                    from clutchcal.ingest.mcap_typed import protobuf_schema

                    name, fds, cls = protobuf_schema(topic + suffix, fields)
                    sid = w.register_schema(name, "protobuf", fds)
                    cid = w.register_channel(topic, "protobuf", sid)
                    enc.append((cid, lambda m, cls=cls: cls(**m).SerializeToString()))
                else:
                    schema = {"type": "object", "properties": {
                        g: {"type": "object", "properties": {n: {"type": "number"}
                                                             for n in ns}}
                        for g, ns in present.items()}}
                    sid = w.register_schema(topic.rsplit("/", 1)[-1] + suffix,
                                            "jsonschema", json.dumps(schema).encode())
                    cid = w.register_channel(topic, "json", sid)
                    enc.append((cid, lambda m: json.dumps(m).encode()))
            seq = [0] * len(chans)
            for j, i in zip(k, at):
                cid, encode = enc[j]
                ns = stamps[j][i]
                w.add_message(cid, log_time=ns, data=encode(message(j, i)),
                              publish_time=ns, sequence=seq[j])
                seq[j] += 1
            w.finish()

    return write_atomic(path, write, force=force)
