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

from clutchcal.errors import LogFormatError, first_line
from clutchcal.ingest import dbc as dbcmod
from clutchcal.ingest.canonical import file_sha256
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


def parse_candump_lines(stream: TextIO) -> tuple[Frames, dict]:
    """:func:`parse_candump` line by line in Python (the reference of the fast parser)."""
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


def parse_candump(stream: TextIO) -> tuple[Frames, dict]:
    """Frames of a candump ``-L`` log (``(ts) iface ID#DATA``, ``ID##F DATA`` for FD).

    Damaged lines are skipped and counted; remote and error frames are ignored. The
    text is parsed vectorized (:func:`parse_candump_bytes`).
    """
    text = stream.read()
    try:
        data = text.encode("latin-1")
    except UnicodeEncodeError:  # not a file's text: line by line
        return parse_candump_lines(io.StringIO(text, newline="\n"))
    return parse_candump_bytes(data)


# -- vectorized candump parser --------------------------------------------------------

_GOOD, _IGNORED, _BADLINE = 1, 2, 3
_O, _C, _SP, _H, _D, _R, _r = (ord(c) for c in "() #.Rr")


def _pair_luts() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Byte value of hex digits; value of two-byte (little-endian) decimal and hex pairs
    (-1: not digits)."""
    hexd = np.full(256, -1, dtype=np.int16)
    for i, c in enumerate(b"0123456789abcdef"):
        hexd[c] = i
    for i, c in enumerate(b"ABCDEF", 10):
        hexd[c] = i
    dec = np.where((hexd >= 0) & (hexd < 10) & (np.arange(256) < 0x3A), hexd, -1)
    u = np.arange(65536)
    a, b = u & 0xFF, u >> 8  # first byte, second byte
    hex2 = np.where((hexd[a] >= 0) & (hexd[b] >= 0), hexd[a] * 16 + hexd[b], -1)
    dec2 = np.where((dec[a] >= 0) & (dec[b] >= 0), dec[a] * 10 + dec[b], -1)
    return hexd, dec2.astype(np.int16), hex2.astype(np.int16)


_HEX1, _DEC2, _HEX2 = _pair_luts()


def _number(block: np.ndarray, base: int, ok: np.ndarray) -> np.ndarray:
    """(m, k) digit bytes as int64 numbers in ``base`` (10 or 16); clears ``ok`` where a
    byte is not a digit."""
    m, k = block.shape
    num = np.zeros(m, dtype=np.int64)
    j0 = k % 2
    if j0:
        d = _HEX1[block[:, 0]]
        ok &= (d >= 0) & (d < base)
        num += d
    if k > j0:
        v = (_DEC2 if base == 10 else _HEX2)[block[:, j0:].view("<u2")]
        for j in range(v.shape[1]):
            col = v[:, j]
            ok &= col >= 0
            num *= base * base
            num += col
    return num


def _layout(line: bytes):
    """Field offsets ``(dot, close, sp2, ph, fd)`` of a line of the fast layout."""
    dot, close = line.find(b"."), line.find(b")")
    sp2 = line.find(b" ", close + 2)
    ph = line.find(b"#", sp2 + 1)
    if not (line[:1] == b"(" and 1 < dot < close and line[close + 1:close + 2] == b" "
            and sp2 > close + 2 and 1 <= ph - sp2 - 1 <= 8 and close - 1 <= 17):
        return None
    return dot, close, sp2, ph, line[ph + 1:ph + 2] == b"#"


def _fast_group(M, lens, dot, close, sp2, ph, fd):
    """Lines of one layout: rows of ``M`` (each line's bytes from its start) with the
    field offsets the same for every row. Good and ignored rows and the fields."""
    m = M.shape[0]
    ok = np.ones(m, dtype=bool)
    k, L = close - dot - 1, ph - sp2 - 1
    num = _number(M[:, 1:dot], 10, ok) * 10 ** k + _number(M[:, dot + 1:close], 10, ok)
    ok &= num <= (1 << 53)
    # N and 10**k are exact doubles: N / 10**k is one correctly rounded division, the
    # double that float() gives for the text
    t = num.astype(np.float64) / float(10 ** k)
    for j in range(close + 2, sp2):  # the interface: one printable word
        ok &= (M[:, j] - np.uint8(0x21)) < 0x5E
    cid = _number(M[:, sp2 + 1:ph], 16, ok)
    nxt = M[:, ph + 1]
    ignored = ok & (((cid & 0x20000000) != 0)
                    | (not fd) & (ph + 1 < lens) & ((nxt == _R) | (nxt == _r)))
    p0 = ph + 3 if fd else ph + 1
    nchar = lens - p0
    ok &= (nchar >= 0) & (nchar % 2 == 0) & (nchar <= (128 if fd else 16))
    if fd:
        ok &= _HEX1[M[:, ph + 2]] >= 0
    ok &= ~ignored
    nb = np.where(ok, nchar // 2, 0)
    w = int(nb.max()) if m else 0
    pay = np.zeros((m, w), dtype=np.uint8)
    if w:
        v = _HEX2[M[:, p0:p0 + 2 * w].view("<u2")]
        for j in range(w):
            inr = nb > j
            ok &= ~inr | (v[:, j] >= 0)
            pay[:, j] = np.where(inr, v[:, j], 0)
    return ok, ignored, (t, (cid & 0x1FFFFFFF).astype(np.uint32), L > 3,
                         nb.astype(np.int16), pay, fd)


def _windows(buf: np.ndarray, width: int) -> np.ndarray:
    """(len(buf) - width, width) view: row i is ``buf[i:i + width]``."""
    return np.lib.stride_tricks.as_strided(buf, shape=(buf.shape[0] - width, width),
                                           strides=(1, 1), writeable=False)


def _fast_lines(data, bufp, starts, lens, cand, width):
    """Fast-parse lines ``cand`` (no longer than ``width``): kind codes and frames.

    Layouts are taken from the first line not yet parsed; the lines with its literal
    characters at its offsets are parsed as a group (a few groups: standard, extended
    IDs, FD); what is left after 16 layouts goes to the line parser.
    """
    M = _windows(bufp, width)[starts[cand]]
    ln = lens[cand]
    kinds = np.full(cand.shape[0], 255, dtype=np.uint8)
    out = []
    rem = np.arange(cand.shape[0])
    tries = 0
    while rem.shape[0] and tries < 16:
        i = int(cand[rem[0]])
        lay = _layout(data[starts[i]:starts[i] + lens[i]])
        if lay is None:
            rem = rem[1:]
            continue
        tries += 1
        dot, close, sp2, ph, fd = lay
        rows = slice(None) if rem.shape[0] == M.shape[0] else rem
        match = ln[rem] > ph
        for c, ch in ((0, _O), (dot, _D), (close, _C), (close + 1, _SP), (sp2, _SP),
                      (ph, _H)):
            match &= M[rows, c] == ch
        nx = M[rows, min(ph + 1, width - 1)] == _H
        match &= nx if fd else ~nx
        g = rem if match.all() else rem[match]
        rem = rem[:0] if match.all() else rem[~match]
        Mg = M if g.shape[0] == M.shape[0] else M[g]
        good, ign, fields = _fast_group(Mg, ln[g], dot, close, sp2, ph, fd)
        kinds[g[ign]] = _IGNORED
        kinds[g[good]] = _GOOD
        if good.any():
            sel = slice(None) if good.all() else np.flatnonzero(good)
            out.append((cand[g[sel]],) + tuple(
                f[sel] if isinstance(f, np.ndarray) and f.ndim else f for f in fields))
    return kinds, out


def parse_candump_bytes(data: bytes) -> tuple[Frames, dict]:
    """:func:`parse_candump` of a candump log's bytes (lines end in ``\\n``).

    Lines of the common layouts (``(1700000000.123456) can0 1A2#DEADBEEF``, ``ID##F``
    CAN FD, ``ID#R`` remote) are parsed with numpy on the byte array, a group of lines
    with the same field offsets at a time: timestamps as exact decimal integers, IDs
    and data as hex pairs. Every other line (other spacing, damage) goes to the line
    parser, so the frames and counts are those of :func:`parse_candump_lines`.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(buf == 10)
    if buf.shape[0] and buf[-1] != 10:  # a last line without newline
        ends = np.append(ends, buf.shape[0])
    starts = np.empty_like(ends)
    if ends.shape[0]:
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
    lens = ends - starts
    kind = np.where(lens > 0, np.uint8(255), np.uint8(0))
    fast = []
    if buf.shape[0]:
        first = buf[np.minimum(starts, buf.shape[0] - 1)] == _O
        top = 256
        bufp = np.concatenate([buf, np.zeros(top + 2, dtype=np.uint8)])
        for lo, hi in ((8, 64), (65, top)):
            cand = np.flatnonzero(first & (lens >= lo) & (lens <= hi))
            if cand.shape[0]:
                width = int(lens[cand].max()) + 2
                kinds, out = _fast_lines(data, bufp, starts, lens, cand, width)
                kind[cand] = kinds
                fast += out
    slow = []
    for i in np.flatnonzero(kind == 255).tolist():
        r = _candump_line(data[starts[i]:ends[i]].decode("latin-1"))
        if r is None:
            kind[i] = _BADLINE
        elif r == "ignored":
            kind[i] = _IGNORED
        elif r == "empty":
            kind[i] = 0
        else:
            kind[i] = _GOOD
            slow.append((i, r))
    return _assemble(kind, fast, slow)


def _assemble(kind, fast, slow) -> tuple[Frames, dict]:
    """Frames in file order from the fast-parsed groups and the slow lines' tuples."""
    isgood = kind == _GOOD
    row_of = np.cumsum(isgood) - 1  # line -> frame row
    n = int(row_of[-1]) + 1 if kind.shape[0] else 0
    bad = np.flatnonzero(kind == _BADLINE)
    counts = {"skipped_lines": int(bad.shape[0]),
              "first_bad_line": int(bad[0]) + 1 if bad.shape[0] else 0,
              "ignored_frames": int(np.count_nonzero(kind == _IGNORED))}
    if len(fast) == 1 and not slow and fast[0][0].shape[0] == n:
        lines, ft, fid, fext, flen, pay, ffd = fast[0]  # one layout, every line: as is
        width = (int(flen.max()) if n else 8) + 8
        data = np.zeros((n, width), dtype=np.uint8)
        data[:, :pay.shape[1]] = pay
        return Frames(ft, fid, np.full(n, fext), flen, data, np.full(n, ffd)), counts
    lengths = np.zeros(n, dtype=np.int16)
    time = np.zeros(n, dtype=np.float64)
    ids = np.zeros(n, dtype=np.uint32)
    ext = np.zeros(n, dtype=bool)
    fd = np.zeros(n, dtype=bool)
    rows = []
    for lines, ft, fid, fext, flen, _, ffd in fast:
        row = row_of[lines]
        time[row], ids[row], ext[row], lengths[row], fd[row] = ft, fid, fext, flen, ffd
        rows.append(row)
    srow = row_of[[i for i, _ in slow]].tolist() if slow else []
    for j, (_, r) in zip(srow, slow):
        time[j], ids[j], ext[j], lengths[j], fd[j] = r[0], r[1], r[2], len(r[3]), r[4]
    width = (int(lengths.max()) if n else 8) + 8
    data = np.zeros((n, width), dtype=np.uint8)
    for row, f in zip(rows, fast):
        data[row, :f[5].shape[1]] = f[5]
    for j, (_, r) in zip(srow, slow):
        data[j, :len(r[3])] = np.frombuffer(r[3], dtype=np.uint8)
    return Frames(time, ids, ext, lengths, data, fd), counts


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
        damaged = first_line(e)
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
    if fmt == "candump":
        data = p.read_bytes()
        if b"\r" in data:  # universal newlines, as text mode reads them
            data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        return parse_candump_bytes(data)
    if fmt == "asc":
        with open(p, encoding="latin-1", newline=None) as f:
            return parse_asc(f)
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
    db = dbcmod.resolve(dbc)
    try:
        frames, counts = read_frames(p, fmt)
    except UnicodeDecodeError as e:  # pragma: no cover - latin-1 decodes everything
        raise LogFormatError(f"cannot read: {e}", path=p) from None
    _warn_damage(p, counts)
    if len(frames) == 0:
        raise LogFormatError("no CAN frames in the log", path=p,
                             hint=f"is it a {fmt} file?")
    series, dec, meta = decode_bus(frames, db, p)
    if not series:
        raise LogFormatError(f"none of the {len(frames)} frames has an ID in the DBC "
                             f"({dec['unknown_ids']} unknown IDs)", path=p,
                             hint="give the log's DBC with --dbc FILE")
    meta = {"format": fmt, "sha256": file_sha256(p), **meta,
            **{k: v for k, v in counts.items() if v}}
    return Sources(series, str(p), meta)


def decode_bus(frames: Frames, db: dbcmod.Dbc, path: Path) -> tuple[dict, dict, dict]:
    """``(series, counts, meta)``: ``frames`` decoded with ``db``, times from the first
    frame's (its absolute time in ``meta["time_origin_s"]``), frames shorter than their
    message skipped with a warning naming ``path``. Shared by the CAN and MDF4 readers.
    """
    t0 = float(np.nanmin(frames.time)) if np.isfinite(frames.time).any() else 0.0
    frames = Frames(frames.time - t0, frames.ids, frames.extended, frames.length,
                    frames.data, frames.fd)
    series, dec = decode_frames(frames, db)
    if dec["short_frames"]:
        total = sum(dec["short_frames"].values())
        detail = ", ".join(f"{k}: {v}" for k, v in dec["short_frames"].items())
        warnings.warn(f"{path}: skipped {total} frame(s) shorter than their DBC message "
                      f"({detail})", stacklevel=3)
    meta = {"frames": len(frames), "time_origin_s": t0, "dbc": list(db.paths),
            "skipped_unknown_id_frames": dec["unknown_id_frames"],
            "skipped_short_frames": sum(dec["short_frames"].values())}
    return series, dec, meta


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
