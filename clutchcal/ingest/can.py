"""CAN dumps: candump ``.log``, Vector ``.asc`` and ``.blf``, PEAK ``.trc``.

Frames are read into flat arrays (:class:`Frames`): candump and ASC text with this
module's own tolerant line parsers, which skip damaged lines with a count (python-can's
candump reader stops at the first bad line); BLF and TRC with python-can's readers,
keeping every frame read before damage. Frames are then decoded per arbitration ID with
the vectorized decoder of :mod:`clutchcal.ingest.dbc`; each ``MESSAGE.SIGNAL`` becomes
a source with the timestamps of the frames that carry it. Frames of IDs the DBC does
not know are counted, not errors; frames shorter than their message are skipped with a
count.

Times are made relative to the first frame (its absolute time is
``meta["time_origin_s"]``).

Writing encodes a :class:`Log`'s canonical signals into the messages of the project DBC
(``clutchcal/data/clutchcal.dbc``) at each message's cycle time.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from clutchcal.errors import LogFormatError
from clutchcal.ingest import dbc as dbcmod
from clutchcal.ingest.csv_parquet import file_sha256
from clutchcal.ingest.sources import Series, Sources

#: CAN FD data lengths by DLC
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class Frames:
    """CAN frames as arrays.

    Attributes
    ----------
    time : (n,) [s]
    ids : (n,) arbitration IDs (without the extended flag)
    extended : (n,) 29-bit IDs
    length : (n,) data bytes
    data : (n, max_length + 8) uint8, zero padded
    fd : (n,) CAN FD frames
    """

    time: np.ndarray
    ids: np.ndarray
    extended: np.ndarray
    length: np.ndarray
    data: np.ndarray
    fd: np.ndarray

    def __len__(self) -> int:
        return self.time.shape[0]


def frames_from_lists(time, ids, ext, payloads: Sequence[bytes], fd) -> Frames:
    """Pack per-frame lists into :class:`Frames`."""
    n = len(payloads)
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int16, count=n)
    width = (int(lengths.max()) if n else 8) + 8
    buf = np.zeros((n, width), dtype=np.uint8)
    if n:
        flat = np.frombuffer(b"".join(payloads), dtype=np.uint8)
        rows = np.repeat(np.arange(n), lengths)
        starts = np.cumsum(lengths) - lengths
        cols = np.arange(flat.shape[0]) - np.repeat(starts, lengths)
        buf[rows, cols] = flat
    return Frames(np.asarray(time, dtype=np.float64), np.asarray(ids, dtype=np.uint32),
                  np.asarray(ext, dtype=bool), lengths, buf, np.asarray(fd, dtype=bool))


# -- text parsers ----------------------------------------------------------------


@dataclass
class _Acc:
    time: list
    ids: list
    ext: list
    data: list
    fd: list
    skipped: int = 0
    first_bad: int = 0
    ignored: int = 0

    def bad(self, lineno: int) -> None:
        self.skipped += 1
        if not self.first_bad:
            self.first_bad = lineno

    def frames(self) -> Frames:
        return frames_from_lists(self.time, self.ids, self.ext, self.data, self.fd)


def _new_acc() -> _Acc:
    return _Acc([], [], [], [], [])


def _candump_line(line: str):
    """One candump line: (ts, id, ext, payload, fd), "ignored", "empty" or None (bad)."""
    parts = line.split()
    if not parts:
        return "empty"
    try:
        if len(parts) < 3 or parts[0][0] != "(" or parts[0][-1] != ")":
            raise ValueError
        ts = float(parts[0][1:-1])
        ident, sep, rest = parts[2].partition("#")
        if not sep or not 1 <= len(ident) <= 8:
            raise ValueError
        cid = int(ident, 16)
        ext = len(ident) > 3
        if cid & 0x20000000 or rest[:1] in ("R", "r"):  # error or remote frame
            return "ignored"
        fd = rest[:1] == "#"
        if fd:
            int(rest[1], 16)
            rest = rest[2:]
        payload = bytes.fromhex(rest.replace(".", ""))
        if len(payload) > (64 if fd else 8) or ts != ts:
            raise ValueError
    except (ValueError, IndexError):
        return None
    return ts, cid & 0x1FFFFFFF, ext, payload, fd


def parse_candump(stream: TextIO) -> tuple[Frames, dict]:
    """Frames of a candump ``-L`` log (``(ts) iface ID#DATA``, ``ID##F DATA`` for FD).

    Damaged lines are skipped and counted; remote and error frames are ignored.
    """
    acc = _new_acc()
    for lineno, line in enumerate(stream, 1):
        r = _candump_line(line)
        if r is None:
            acc.bad(lineno)
        elif r == "ignored":
            acc.ignored += 1
        elif r != "empty":
            acc.time.append(r[0])
            acc.ids.append(r[1])
            acc.ext.append(r[2])
            acc.data.append(r[3])
            acc.fd.append(r[4])
    return acc.frames(), {"skipped_lines": acc.skipped, "first_bad_line": acc.first_bad,
                          "ignored_frames": acc.ignored}


_ASC_HEADER = ("date", "base", "internal", "no", "//", "begin", "end", "start",
               "version")


def parse_asc(stream: TextIO) -> tuple[Frames, dict]:
    """Frames of a Vector ASCII log (classic CAN and CANFD lines).

    Header lines are read (``base hex|dec``, ``timestamps absolute|relative``);
    events other than data frames (error frames, statistics, remote frames) are
    ignored; damaged lines are skipped and counted.
    """
    acc = _new_acc()
    base, relative, last = 16, False, 0.0
    for lineno, line in enumerate(stream, 1):
        parts = line.split()
        if not parts:
            continue
        head = parts[0].lower()
        if head in _ASC_HEADER or head.startswith("//"):
            if head == "base" and len(parts) >= 2:
                base = 16 if parts[1].lower() == "hex" else 10
                relative = "relative" in line.lower()
            continue
        try:
            ts = float(parts[0])
            if relative:
                ts = last + ts
            last = ts
            if len(parts) > 1 and parts[1].upper() == "CANFD":
                i = 4  # ts CANFD ch dir id [name] brs esi dlc len data...
                ident = parts[i]
                j = i + 1
                if parts[j] not in ("0", "1"):
                    j += 1
                dlen = int(parts[j + 3])
                payload = bytes(int(b, 16) for b in parts[j + 4:j + 4 + dlen])
                fd = True
            else:
                if len(parts) < 4 or parts[3].lower() not in ("rx", "tx"):
                    acc.ignored += 1  # error frames, statistics, events
                    continue
                ident = parts[2]
                kind = parts[4].lower() if len(parts) > 4 else ""
                if kind == "r":
                    acc.ignored += 1
                    continue
                if kind != "d":
                    raise ValueError
                dlc = int(parts[5], 16)
                dlen = dlc if dlc <= 8 else 8
                payload = bytes(int(b, 16) for b in parts[6:6 + dlen])
                fd = False
            if len(payload) != dlen:
                raise ValueError
            ext = ident[-1] in "xX"
            cid = int(ident.rstrip("xX"), base)
        except (ValueError, IndexError):
            acc.bad(lineno)
            continue
        acc.time.append(ts)
        acc.ids.append(cid & 0x1FFFFFFF)
        acc.ext.append(ext)
        acc.data.append(payload)
        acc.fd.append(fd)
    return acc.frames(), {"skipped_lines": acc.skipped, "first_bad_line": acc.first_bad,
                          "ignored_frames": acc.ignored}


def _read_python_can(path: Path, fmt: str) -> tuple[Frames, dict]:
    """BLF or TRC through python-can's readers, keeping the frames before any damage."""
    import can

    acc = _new_acc()
    damaged = ""
    reader_cls = can.BLFReader if fmt == "blf" else can.TRCReader
    try:
        reader = reader_cls(str(path))
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                acc.ignored += 1
                continue
            acc.time.append(msg.timestamp)
            acc.ids.append(msg.arbitration_id)
            acc.ext.append(msg.is_extended_id)
            acc.data.append(bytes(msg.data))
            acc.fd.append(bool(msg.is_fd))
    except Exception as e:  # python-can raises many types on damaged files
        damaged = (str(e).splitlines() or [type(e).__name__])[0][:100] or type(e).__name__
    finally:
        try:
            reader.stop()
        except Exception:
            pass
    if damaged and not acc.time:
        raise LogFormatError(f"cannot read {fmt.upper()}: {damaged}", path=path)
    return acc.frames(), {"damaged": damaged, "ignored_frames": acc.ignored}


def read_frames(path: str | Path, fmt: str) -> tuple[Frames, dict]:
    """All readable frames of a CAN log file and what was skipped."""
    p = Path(path)
    if fmt in ("candump", "asc"):
        with open(p, encoding="latin-1", newline=None) as f:
            return (parse_candump if fmt == "candump" else parse_asc)(f)
    return _read_python_can(p, fmt)


# -- decoding -----------------------------------------------------------------------


def decode_frames(frames: Frames, dbc: dbcmod.Dbc) -> tuple[dict[str, Series], dict]:
    """Every ``MESSAGE.SIGNAL`` of the frames the DBC knows, per-ID vectorized.

    Returns
    -------
    series, counts
        Sources by name; counts of ``unknown_id_frames``, ``short_frames`` (by message)
        and ``decoded_frames``.
    """
    known = dbcmod.message_keys(dbc)
    keys = dbcmod.frame_keys(frames.ids, frames.extended)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    edges = np.concatenate([[0], np.flatnonzero(np.diff(sk)) + 1, [sk.shape[0]]])
    series: dict[str, Series] = {}
    unknown, short, decoded = 0, {}, 0
    unknown_ids = set()
    for a, b in zip(edges[:-1], edges[1:]):
        if a == b:
            continue
        msg = known.get(int(sk[a]))
        if msg is None:
            unknown += int(b - a)
            unknown_ids.add(int(sk[a]))
            continue
        idx = order[a:b]
        ok = frames.length[idx] >= msg.length
        if not ok.all():
            short[msg.name] = int((~ok).sum())
            idx = idx[ok]
        if idx.shape[0] == 0:
            continue
        width = msg.length + 8
        data = frames.data[idx]
        if data.shape[1] < width:
            data = np.pad(data, ((0, 0), (0, width - data.shape[1])))
        t = frames.time[idx]
        decoded += idx.shape[0]
        for name, (vals, mask) in dbcmod.decode_message(data, msg).items():
            if vals.shape[0] == 0:  # a multiplexed signal no frame carried
                continue
            sig = next(s for s in msg.signals if s.name == name)
            series[f"{msg.name}.{name}"] = Series(vals, t if mask is None else t[mask],
                                                  sig.unit)
    return series, {"unknown_id_frames": unknown, "unknown_ids": len(unknown_ids),
                    "short_frames": short, "decoded_frames": decoded}


def read_can_sources(path: str | Path, *, dbc: Sequence = (), fmt: str = "candump"
                     ) -> Sources:
    """Decoded sources of a CAN log (candump, asc, blf, trc).

    Parameters
    ----------
    path
        The log.
    dbc
        DBC files (or loaded :class:`~clutchcal.ingest.dbc.Dbc`); none: the project
        DBC of simulated logs.
    fmt
        ``"candump"``, ``"asc"``, ``"blf"`` or ``"trc"``.
    """
    p = Path(path)
    db = dbcmod.load_dbc(list(dbc) or [dbcmod.project_dbc_path()])
    try:
        frames, counts = read_frames(p, fmt)
    except UnicodeDecodeError as e:  # pragma: no cover - latin-1 decodes everything
        raise LogFormatError(f"cannot read: {e}", path=p) from None
    _warn_damage(p, counts)
    if len(frames) == 0:
        raise LogFormatError("no CAN frames in the log", path=p,
                             hint=f"is it a {fmt} file?")
    t0 = float(np.nanmin(frames.time)) if np.isfinite(frames.time).any() else 0.0
    frames = Frames(frames.time - t0, frames.ids, frames.extended, frames.length,
                    frames.data, frames.fd)
    series, dec = decode_frames(frames, db)
    if dec["short_frames"]:
        total = sum(dec["short_frames"].values())
        detail = ", ".join(f"{k}: {v}" for k, v in dec["short_frames"].items())
        warnings.warn(f"{p}: skipped {total} frame(s) shorter than their DBC message "
                      f"({detail})", stacklevel=2)
    if not series:
        raise LogFormatError(f"none of the {len(frames)} frames has an ID in the DBC "
                             f"({dec['unknown_ids']} unknown IDs)", path=p,
                             hint="give the log's DBC with --dbc FILE")
    meta = {"format": fmt, "sha256": file_sha256(p), "frames": len(frames),
            "time_origin_s": t0,
            "dbc": list(db.paths), **{k: v for k, v in counts.items() if v},
            "skipped_unknown_id_frames": dec["unknown_id_frames"],
            "skipped_short_frames": sum(dec["short_frames"].values())}
    return Sources(series, str(p), meta)


def _warn_damage(p: Path, counts: dict) -> None:
    if counts.get("skipped_lines"):
        warnings.warn(f"{p}: skipped {counts['skipped_lines']} unreadable line(s) "
                      f"(first at line {counts['first_bad_line']}); kept every good frame",
                      stacklevel=3)
    if counts.get("damaged"):
        warnings.warn(f"{p}: the file is damaged ({counts['damaged']}); kept the frames "
                      "before the damage", stacklevel=3)


# -- writing --------------------------------------------------------------------------


def _unit_factor(unit: str | None, si_unit: str, name: str, radius: float) -> float:
    """SI value per unit value (to_si of 1)."""
    from clutchcal.ingest.units import to_si

    return float(to_si(np.ones(1), unit, si_unit, signal=name, wheel_radius=radius)[0])


def frames_from_log(log, db: dbcmod.Dbc, *, wheel_radius: float) -> Frames:
    """Encode a log's canonical signals into the DBC's messages at their cycle times.

    Signals are sampled at each message's times (held for flags and enums, linear
    otherwise) within the log's segments, converted to the DBC's units (a linear wheel
    speed with ``wheel_radius`` [m]) and quantized by the encoder.
    """
    from clutchcal.ingest.resample import hold_previous, interp_linear
    from clutchcal.signals import SIGNALS, is_held

    t_all, id_all, ext_all, data_all, order_all = [], [], [], [], []
    for k, msg in enumerate(db.messages.values()):
        period = (msg.cycle_time_ms or 10.0) / 1000.0
        present = [s for s in msg.signals if s.name in log.signals]
        if not present:
            continue
        times = np.concatenate([
            log.time[a] + period * np.arange(int(np.floor((log.time[b - 1] - log.time[a])
                                                          / period + 1e-9)) + 1)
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


#: BLF and TRC store wall-clock times; logs starting at 0 s are written from this epoch
EPOCH = 0.0


def write_can_log(log, path: str | Path, *, force: bool = False, fmt: str = "candump",
                  dbc: Sequence = ()) -> Path:
    """Write ``log`` as a CAN dump encoded with the project DBC (or ``dbc``)."""
    from clutchcal.outputs import write_atomic
    from clutchcal.params import default_params

    db = dbcmod.load_dbc(list(dbc) or [dbcmod.project_dbc_path()])
    frames = frames_from_log(log, db, wheel_radius=default_params().vehicle.wheel_radius)
    if fmt in ("blf", "trc", "asc"):
        frames = Frames(frames.time + EPOCH, frames.ids, frames.extended, frames.length,
                        frames.data, frames.fd)
    return write_atomic(path, lambda tmp: write_frames(frames, tmp, fmt), force=force)
