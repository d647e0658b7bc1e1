"""CAN frames as flat arrays (:class:`Frames`), what every CAN reader returns.

A frame's bus is an index into ``Frames.buses``, the bus names of the log: the
interface of a candump log (``can0``, ``vcan1``) or ``can<N>`` for the 1-based channel
number of Vector ASC and BLF, PEAK TRC and MDF4 bus logging (``can1``, ``can2``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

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
    bus : (n,) index into ``buses`` of each frame's bus, or None: one bus
    buses : the bus names (empty: one unnamed bus)
    """

    time: np.ndarray
    ids: np.ndarray
    extended: np.ndarray
    length: np.ndarray
    data: np.ndarray
    fd: np.ndarray
    bus: np.ndarray | None = None
    buses: tuple[str, ...] = ()

    def __len__(self) -> int:
        return self.time.shape[0]

    def bus_codes(self) -> np.ndarray:
        """(n,) bus index of each frame (zeros for one unnamed bus)."""
        if self.bus is None:
            return np.zeros(len(self), dtype=np.int64)
        return self.bus.astype(np.int64, copy=False)

    def with_time(self, time: np.ndarray) -> "Frames":
        """The same frames at other times."""
        return Frames(time, self.ids, self.extended, self.length, self.data, self.fd,
                      self.bus, self.buses)


def bus_index(names: Sequence[str]) -> tuple[np.ndarray | None, tuple[str, ...]]:
    """Per-frame bus names -> ``(codes, buses)`` in order of first appearance."""
    if not len(names):
        return None, ()
    table: dict[str, int] = {}
    codes = np.fromiter((table.setdefault(b, len(table)) for b in names),
                        dtype=np.uint16, count=len(names))
    return codes, tuple(table)


def frames_from_lists(time, ids, ext, payloads: Sequence[bytes], fd,
                      bus: Sequence[str] | None = None) -> Frames:
    """Pack per-frame lists into :class:`Frames` (``bus``: per-frame bus names)."""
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
    codes, buses = bus_index(bus) if bus is not None else (None, ())
    return Frames(np.asarray(time, dtype=np.float64), np.asarray(ids, dtype=np.uint32),
                  np.asarray(ext, dtype=bool), lengths, buf, np.asarray(fd, dtype=bool),
                  codes, buses)


def concat_frames(parts: Sequence[Frames]) -> Frames:
    """Frames of several parts (their buses merged by name)."""
    width = max(f.data.shape[1] for f in parts)
    buses: dict[str, int] = {}
    codes = []
    for f in parts:
        if not f.buses:
            codes.append(np.full(len(f), buses.setdefault("", len(buses)), np.uint16))
            continue
        lut = np.array([buses.setdefault(b, len(buses)) for b in f.buses], np.uint16)
        codes.append(lut[f.bus_codes()])
    names = tuple(buses)
    named = names != ("",)
    return Frames(np.concatenate([f.time for f in parts]),
                  np.concatenate([f.ids for f in parts]),
                  np.concatenate([f.extended for f in parts]),
                  np.concatenate([f.length for f in parts]),
                  np.concatenate([np.pad(f.data, ((0, 0), (0, width - f.data.shape[1])))
                                  for f in parts]),
                  np.concatenate([f.fd for f in parts]),
                  np.concatenate(codes) if named else None, names if named else ())


@dataclass
class FrameAcc:
    """Frames collected line by line, and what was skipped."""

    time: list = field(default_factory=list)
    ids: list = field(default_factory=list)
    ext: list = field(default_factory=list)
    data: list = field(default_factory=list)
    fd: list = field(default_factory=list)
    bus: list = field(default_factory=list)
    skipped: int = 0
    first_bad: int = 0
    ignored: int = 0

    def add(self, ts: float, cid: int, ext: bool, payload: bytes, fd: bool,
            bus: str) -> None:
        self.time.append(ts)
        self.ids.append(cid)
        self.ext.append(ext)
        self.data.append(payload)
        self.fd.append(fd)
        self.bus.append(bus)

    def bad(self, lineno: int) -> None:
        self.skipped += 1
        if not self.first_bad:
            self.first_bad = lineno

    def frames(self) -> Frames:
        return frames_from_lists(self.time, self.ids, self.ext, self.data, self.fd,
                                 self.bus)

    def counts(self) -> dict:
        return {"skipped_lines": self.skipped, "first_bad_line": self.first_bad,
                "ignored_frames": self.ignored}
