"""Writing CAN dumps: a :class:`~clutchcal.signals.Log`'s canonical signals encoded into
the messages of the project DBC (``clutchcal/data/clutchcal.dbc``, or others), each
message at its signals' own delivery instants (:attr:`~clutchcal.signals.Log.updates`,
:mod:`clutchcal.ingest.deliveries`) or, when none of them has any, at its cycle time
(at most the log's rate), as candump ``-L``, Vector ASC or BLF, or PEAK TRC.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from clutchcal.errors import LogFormatError
from clutchcal.ingest import dbc as dbcmod
from clutchcal.ingest.can_frames import Frames


def _unit_factor(unit: str | None, si_unit: str, name: str, radius: float) -> float:
    """SI value per unit value (to_si of 1)."""
    from clutchcal.ingest.units import to_si

    return float(to_si(np.ones(1), unit, si_unit, signal=name, wheel_radius=radius)[0])


def frames_from_log(log, db: dbcmod.Dbc, *, wheel_radius: float) -> Frames:
    """Encode a log's canonical signals into the DBC's messages.

    A message carrying a signal with delivery instants goes at the instants of the
    first such (:func:`~clutchcal.ingest.deliveries.message_rows`), each
    signal with the value the raster holds for its latest delivery; the other messages go at
    their cycle times (at every sample of a log slower than that), their signals
    sampled there (held for flags and enums, linear otherwise), within the log's
    segments. Values are converted to the DBC's units (a
    linear wheel speed with ``wheel_radius`` [m]) and quantized by the encoder.
    """
    from clutchcal.ingest.deliveries import delivery_rows, message_rows
    from clutchcal.ingest.resample import hold_previous, interp_linear
    from clutchcal.signals import SIGNALS, is_held, log_dt

    t_all, id_all, ext_all, data_all, order_all = [], [], [], [], []
    for k, msg in enumerate(db.messages.values()):
        period = (msg.cycle_time_ms or 10.0) / 1000.0
        present = [s for s in msg.signals if s.name in log.signals]
        if not present:
            continue
        timed = message_rows(log, [s.name for s in present])
        if timed is not None:
            times, rows = timed
        elif period < log_dt(log) * (1 - 1e-6):  # never faster than the log knows
            times, _ = delivery_rows(log, present[0].name)
        else:
            times = np.concatenate([
                log.time[a] + period * np.arange(int(np.floor(
                    (log.time[b - 1] - log.time[a]) / period + 1e-9)) + 1)
                for a, b in log.segments if b > a])
        values = {}
        muxes = [s for s in msg.signals if any(c.mux_signal == s.name for c in msg.signals)]
        for s in muxes:  # cycle through the multiplexer values whose signals we have
            ids = sorted({i for c in present if c.mux_signal == s.name for i in c.mux_ids})
            ids = ids or sorted({i for c in msg.signals if c.mux_signal == s.name
                                 for i in c.mux_ids})
            values[s.name] = np.asarray(ids, dtype=np.float64)[
                np.arange(times.shape[0]) % len(ids)] * s.scale + s.offset
        for s in msg.signals:
            if "alivecounter" in s.name.lower():
                values[s.name] = (np.arange(times.shape[0]) % (1 << s.length)) * s.scale
        for s in present:
            v = log.signals[s.name]
            if timed is not None:
                si = v[rows[s.name]]
            else:
                f = hold_previous if is_held(s.name) else interp_linear
                si = f(log.time, v, times)
            if s.name in SIGNALS and not is_held(s.name):
                si = si / _unit_factor(s.unit, SIGNALS[s.name].unit, s.name, wheel_radius)
            values[s.name] = si
        data = dbcmod.encode_message(values, msg, times.shape[0])
        t_all.append(times)
        id_all.append(np.full(times.shape[0], msg.frame_id, dtype=np.uint32))
        ext_all.append(np.full(times.shape[0], msg.extended))
        w = np.zeros((times.shape[0], 72), dtype=np.uint8)
        w[:, :data.shape[1]] = data
        data_all.append((w, msg.length))
        order_all.append(np.full(times.shape[0], k))
    if not t_all:
        raise LogFormatError("the log has none of the signals of the DBC", path=log.source)
    t = np.concatenate(t_all)
    o = np.lexsort((np.concatenate(order_all), t))
    lengths = np.concatenate([np.full(w.shape[0], L, dtype=np.int16) for w, L in data_all])
    data = np.concatenate([w for w, _ in data_all])
    width = int(lengths.max()) + 8
    return Frames(t[o], np.concatenate(id_all)[o], np.concatenate(ext_all)[o],
                  lengths[o], np.ascontiguousarray(data[o, :width]),
                  np.zeros(t.shape[0], dtype=bool) | (lengths[o] > 8))


def format_candump(frames: Frames, *, channel: str = "can0") -> str:
    """candump ``-L`` text of the frames."""
    out = io.StringIO()
    for i in range(len(frames)):
        ident = (f"{frames.ids[i]:08X}" if frames.extended[i] else f"{frames.ids[i]:03X}")
        payload = frames.data[i, :frames.length[i]].tobytes().hex().upper()
        sep = "##0" if frames.fd[i] else "#"
        out.write(f"({frames.time[i]:.6f}) {channel} {ident}{sep}{payload}\n")
    return out.getvalue()


def _messages(frames: Frames):
    import can

    for i in range(len(frames)):
        yield can.Message(timestamp=float(frames.time[i]),
                          arbitration_id=int(frames.ids[i]),
                          is_extended_id=bool(frames.extended[i]),
                          is_fd=bool(frames.fd[i]),
                          data=frames.data[i, :frames.length[i]].tobytes(), channel=0)


def write_frames(frames: Frames, path: Path, fmt: str) -> None:
    """Write frames as candump, ASC, BLF or TRC (python-can writers for the last three)."""
    if fmt == "candump":
        path.write_text(format_candump(frames), encoding="ascii")
        return
    import can

    writer_cls = {"asc": can.ASCWriter, "blf": can.BLFWriter, "trc": can.TRCWriter}[fmt]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer = writer_cls(str(path))
        try:
            for m in _messages(frames):
                writer.on_message_received(m)
        finally:
            writer.stop()


def write_can_log(log, path: str | Path, *, force: bool = False, fmt: str = "candump",
                  dbc: Sequence = ()) -> Path:
    """Write ``log`` as a CAN dump encoded with the project DBC (or ``dbc``).

    Linear wheel speeds are encoded with the vehicle's own wheel radius where the log
    knows it (a simulated log's ``meta["plant"]``, as its ESC would), else with the
    built-in vehicle's."""
    from clutchcal.outputs import write_atomic
    from clutchcal.params import default_params

    db = dbcmod.resolve(dbc)
    radius = (log.meta.get("plant") or {}).get("wheel_radius") \
        or default_params().vehicle.wheel_radius
    frames = frames_from_log(log, db, wheel_radius=radius)
    return write_atomic(path, lambda tmp: write_frames(frames, tmp, fmt), force=force)
