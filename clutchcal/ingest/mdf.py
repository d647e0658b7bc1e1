"""MDF4 (``.mf4``) logs via asammdf (optional extra: ``pip install clutchcal[mdf]``).

Every channel becomes a source named as the channel, with its own group's timestamps
and the unit the file states (a map unit that disagrees is a warning naming both).
Channel names repeated in several groups get the group index: ``name[2]``. A channel
with a value-to-text conversion (an enum such as a gear lever position) keeps its raw
numbers. MDF files with raw CAN bus logging (``CAN_DataFrame`` channels, as written by
CANedge loggers, Vector tools or python-can's ``MF4Writer``) are decoded with the DBC
files, by the same vectorized decoder as CAN dumps (the groups of error and remote
frames and LIN events are left out); each ``CAN_DataFrame.BusChannel`` is bus ``can<N>`` (``--dbc can1=FILE``, sources ``can1.MESSAGE.SIGNAL`` when the file
has several). Decoded signals keep the file's time base, the one of its plain channels.
"""

from __future__ import annotations

import gc
import struct
import sys
import warnings
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from clutchcal.errors import LogFormatError, first_line, printable
from clutchcal.ingest.canonical import file_sha256
from clutchcal.ingest.liblog import library_log, say
from clutchcal.ingest.sources import Series, Sources

#: channel groups of bus logging events that are not CAN data frames: not sources
_BUS_EVENTS = ("CAN_ErrorFrame", "CAN_RemoteFrame", "LIN_")

_HINT = "MDF4 support needs asammdf: pip install clutchcal[mdf]"


def _asammdf(p: Path | None = None):
    try:
        import asammdf
    except ImportError:
        raise LogFormatError("cannot read MDF4 without asammdf", path=p, hint=_HINT) from None
    return asammdf


_BLOCK = struct.Struct("<4sIQQ")  # id, reserved, length, link count
#: a channel group's records may hold at most this many bytes, or 1000 times the
#: file's size (compressed data blocks): a damaged cycle count must not make asammdf
#: allocate gigabytes
MAX_GROUP_BYTES = 256 << 20


def check_sizes(p: Path) -> None:
    """Refuse an MDF4 file whose blocks claim more than the file can hold before
    asammdf allocates for them or its C extension reads past the end (a damaged
    ``DZ`` original size crashed it): the ``HD`` block's ``DG`` list is walked; each
    ``CG`` block's cycle count times its record size, and each data block of a
    ``DG`` (``DT``/``DZ`` directly or through ``DL``/``HL`` lists) is checked against
    :data:`MAX_GROUP_BYTES`. Blocks that are not where the links point are left to
    asammdf (it raises on them)."""
    size = p.stat().st_size
    limit = max(MAX_GROUP_BYTES, 1000 * size)

    def refuse(what: str):
        return LogFormatError(f"cannot read MDF: {what} in a file of {size} bytes",
                              path=p, hint="the file is damaged")

    with open(p, "rb") as f:
        def any_block(at: int):
            if not 64 <= at <= size - _BLOCK.size:
                return None
            f.seek(at)
            bid, _, length, nlinks = _BLOCK.unpack(f.read(_BLOCK.size))
            if nlinks > 1 << 20 or length > size - at or length < _BLOCK.size + 8 * nlinks:
                if bid in (b"##DZ", b"##DL", b"##HL", b"##DT", b"##CG", b"##DG"):
                    raise refuse(f"a {bid[2:].decode()} block at byte {at} of "
                                 f"{length} bytes")
                return None
            links = struct.unpack(f"<{nlinks}Q", f.read(8 * nlinks))
            return bid, links, f.read(min(length - _BLOCK.size - 8 * nlinks, 64))

        def block(at: int, want: bytes):
            b = any_block(at)
            return b[1:] if b is not None and b[0] == want else None

        def data_chain(at: int, seen: set) -> None:
            todo = [at]
            while todo and len(seen) < 1_000_000:
                at = todo.pop()
                if not at or at in seen:
                    continue
                seen.add(at)
                b = any_block(at)
                if b is None:
                    continue
                bid, links, data = b
                if bid == b"##DZ" and len(data) >= 24:
                    original, zipped = struct.unpack_from("<QQ", data, 8)
                    if original > limit or zipped > size:
                        raise refuse(f"a DZ block at byte {at} claims {original} bytes "
                                     f"from {zipped}")
                elif bid == b"##HL" and links:
                    todo.append(links[0])
                elif bid == b"##DL" and links:
                    todo.extend(links)

        # the HD's first link (the DG list) is read where MDF4 puts it, whatever its
        # damaged link count says: asammdf follows it regardless
        f.seek(64)
        head = f.read(_BLOCK.size + 8)
        if len(head) < _BLOCK.size + 8 or head[:4] != b"##HD":
            return
        dg, seen = struct.unpack_from("<Q", head, _BLOCK.size)[0], set()
        while dg and dg not in seen and len(seen) < 100_000:
            seen.add(dg)
            b = block(dg, b"##DG")
            if b is None or len(b[0]) < 2 or len(b[1]) < 1:
                return
            rec_id = b[1][0]
            if len(b[0]) > 2:
                data_chain(b[0][2], set())
            cg = b[0][1]
            while cg and cg not in seen and len(seen) < 100_000:
                seen.add(cg)
                c = block(cg, b"##CG")
                if c is None or len(c[1]) < 32:
                    return
                _, cycles, _, _, _, nbytes, inval = struct.unpack_from("<QQHHIII", c[1])
                if cycles * (nbytes + inval + rec_id) > limit:
                    raise refuse(f"a channel group claims {cycles} records of "
                                 f"{nbytes + inval + rec_id} bytes")
                cg = c[0][0] if c[0] else 0
            dg = b[0][0]


def _open(p: Path):
    asammdf = _asammdf(p)
    check_sizes(p)
    err = None
    # a half-built asammdf object fails in its __del__: let it, quietly, right here
    hook, sys.unraisablehook = sys.unraisablehook, lambda *a: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return asammdf.MDF(str(p))
    except Exception as e:  # asammdf raises many types for damaged files
        err = LogFormatError(f"cannot read MDF: {first_line(e)}", path=p)
    finally:
        if err is not None:
            gc.collect()
        sys.unraisablehook = hook
    raise err


def _bus_frames(mdf, gi: int):
    """Frames of a raw CAN bus logging group (``CAN_DataFrame.*`` channels)."""
    from clutchcal.ingest.can_frames import Frames

    def get(name):
        return mdf.get(name, group=gi, raw=True)

    ids_sig = get("CAN_DataFrame.ID")
    t = np.asarray(ids_sig.timestamps, dtype=np.float64)
    ids = np.asarray(ids_sig.samples).astype(np.uint64)
    names = {c.name for c in mdf.groups[gi].channels}
    ext = (np.asarray(get("CAN_DataFrame.IDE").samples).astype(bool)
           if "CAN_DataFrame.IDE" in names else (ids & 0x80000000) != 0)
    ids = (ids & 0x1FFFFFFF).astype(np.uint32)
    raw = get("CAN_DataFrame.DataBytes").samples
    if raw.dtype.kind == "O":  # variable length: list of byte strings
        payloads = [bytes(x) for x in raw]
        width = max((len(x) for x in payloads), default=8)
        data = np.zeros((len(payloads), width), np.uint8)
        for i, x in enumerate(payloads):
            data[i, :len(x)] = np.frombuffer(x, np.uint8)
    else:
        data = np.asarray(raw, dtype=np.uint8).reshape(len(t), -1)
    if "CAN_DataFrame.DataLength" in names:
        length = np.asarray(get("CAN_DataFrame.DataLength").samples).astype(np.int16)
    else:
        length = np.full(len(t), data.shape[1], np.int16)
    fd = (np.asarray(get("CAN_DataFrame.EDL").samples).astype(bool)
          if "CAN_DataFrame.EDL" in names else length > 8)
    buf = np.zeros((len(t), data.shape[1] + 8), np.uint8)
    buf[:, :data.shape[1]] = data
    bus, buses = None, ()
    if "CAN_DataFrame.BusChannel" in names:
        ch = np.asarray(get("CAN_DataFrame.BusChannel").samples).astype(np.int64)
        nums, codes = np.unique(ch, return_inverse=True)
        bus, buses = codes.astype(np.uint16), tuple(f"can{int(c)}" for c in nums)
    return Frames(t, ids, ext, np.minimum(length, data.shape[1]).astype(np.int16), buf, fd,
                  bus, buses)


def _channel(mdf, name: str, gi: int, ci: int):
    """A channel's signal: physical values, or the raw numbers of a value-to-text
    (enum) conversion; None when asammdf cannot read it."""
    try:
        sig = mdf.get(name, group=gi, index=ci)
        if np.asarray(sig.samples).dtype.kind in "SUO":  # texts of a conversion?
            raw = mdf.get(name, group=gi, index=ci, raw=True)
            if np.asarray(raw.samples).dtype.kind in "biuf":
                return raw
    except Exception:  # a channel asammdf cannot read: leave it out
        return None
    return sig


def read_mdf_sources(path: str | Path, *, dbc: Sequence = ()) -> Sources:
    """Sources of an MDF4 file: its channels, and decoded raw CAN bus logging.

    asammdf's own log messages (its stderr handler, tracebacks included) are collected
    while it reads, and said as one warning (:mod:`clutchcal.ingest.liblog`)."""
    p = Path(path)
    _asammdf(p)  # imported first: it adds its own stderr handler when imported
    with library_log("asammdf", stdout=True) as said:
        src = _read_mdf(p, dbc)
    say(p, "asammdf", said)
    return src


def _read_mdf(p: Path, dbc: Sequence) -> Sources:
    mdf = _open(p)
    nothing_decoded = None
    odd: list[str] = []   # channels whose time stamps do not fit their samples
    series: dict[str, Series] = {}
    meta: dict = {"format": "mdf", "sha256": file_sha256(p)}
    aliases: dict[str, str] = {}
    try:
        bus_groups = []
        for gi, group in enumerate(mdf.groups):
            chans = [c.name for c in group.channels]
            if "CAN_DataFrame.ID" in chans:
                bus_groups.append(gi)
                continue
            if any(c.startswith(_BUS_EVENTS) for c in chans):  # error, remote, LIN frames
                continue
            master = mdf.masters_db.get(gi)
            for ci, name in enumerate(chans):
                if ci == master:
                    continue
                sig = _channel(mdf, name, gi, ci)
                if sig is None:
                    continue
                v = np.asarray(sig.samples)
                t = np.asarray(sig.timestamps)
                if v.dtype.kind not in "biuf" or v.ndim != 1:
                    continue
                if t.shape != v.shape or t.dtype.kind not in "biuf":  # damaged master
                    odd.append(name)
                    continue
                key = name if name not in series else f"{name}[{gi}]"
                series[key] = Series(v.astype(np.float64), t.astype(np.float64),
                                     sig.unit or None, flag=v.dtype.kind == "b")
        if bus_groups:
            from clutchcal.ingest import dbc as dbcmod
            from clutchcal.ingest.can import decode_bus
            from clutchcal.ingest.can_frames import concat_frames

            frames = concat_frames([_bus_frames(mdf, gi) for gi in bus_groups])
            decoded, dec, bus_meta = decode_bus(frames, dbcmod.resolve_buses(dbc), p,
                                                rebase=False)
            series.update(decoded)
            if not decoded:
                from clutchcal.ingest.can import _nothing_decoded
                nothing_decoded = _nothing_decoded(frames, dec, dbcmod.resolve_buses(dbc))
            aliases = {k: v for k, v in dec["aliases"].items() if k not in series}
            meta.update(bus_meta)
    except LogFormatError:
        raise
    except Exception as e:
        raise LogFormatError(f"cannot read MDF: {first_line(e)}", path=p) from None
    finally:
        mdf.close()
    if odd:
        warnings.warn(printable(f"{p}: left out {len(odd)} channel(s) whose time stamps do "
                                f"not match their samples (first: {odd[0]})"), stacklevel=3)
    if not series and nothing_decoded:
        raise LogFormatError(f"raw CAN bus logging: {nothing_decoded}", path=p,
                             hint="give the log's DBC with --dbc FILE (or BUS=FILE)")
    if not series:
        raise LogFormatError("no numeric channels in the MDF file", path=p)
    return Sources(series, str(p), meta, aliases=aliases)


#: ``MDF.save`` adds a file-history block stamped with the clock unless told not to
#: (asammdf >= 7.4 takes ``add_history_block``); :func:`_stamp` adds clutchcal's own.
_NO_CLOCK_HISTORY = {"add_history_block": False}


def _stamp(asammdf, mdf, origin: float) -> None:
    """Date the file by the log's own time origin (UNIX seconds), not by the clock,
    so the same log gives the same bytes: the header's start time and one file-history
    block naming clutchcal."""
    from asammdf.blocks.v4_blocks import FileHistory

    from clutchcal import __version__

    when = datetime.fromtimestamp(origin, tz=UTC)
    mdf.header.start_time = when
    fh = FileHistory()
    fh.time_stamp = when
    fh.comment = ("<FHcomment><TX>created</TX><tool_id>clutchcal</tool_id>"
                  f"<tool_vendor>clutchcal</tool_vendor><tool_version>{__version__}"
                  "</tool_version></FHcomment>")
    mdf.file_history.append(fh)


def write_mdf(log, path: str | Path, *, force: bool = False) -> Path:
    """Write ``log`` as MDF 4.10, SI units stated per channel: one channel group per
    set of signals delivered at the same instants (:attr:`~clutchcal.signals.Log.updates`,
    :mod:`clutchcal.ingest.deliveries`), each with its own time channel; the signals
    without delivery instants in one group at every sample."""
    asammdf = _asammdf(Path(path))
    from clutchcal.ingest.deliveries import instant_groups
    from clutchcal.outputs import write_atomic

    groups = instant_groups(log, list(log.signals))

    def write(tmp: Path) -> None:
        mdf = asammdf.MDF(version="4.10")
        _stamp(asammdf, mdf, float(log.meta.get("time_origin_s", 0.0) or 0.0))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for names, inst, rows in groups:
                sigs = [asammdf.Signal(np.asarray(log.signals[k], dtype=np.float64)[rows],
                                       inst, name=k, unit=log.units.get(k, ""))
                        for k in names]
                mdf.append(sigs, comment=f"clutchcal: {log.source}", common_timebase=True)
            # asammdf replaces a suffix other than .mf4: save beside, then move
            out = Path(mdf.save(str(tmp.with_suffix(".mf4")), overwrite=True,
                                compression=2, **_NO_CLOCK_HISTORY))
        mdf.close()
        out.replace(tmp)

    return write_atomic(path, write, force=force)
