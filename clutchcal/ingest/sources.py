"""Raw sources of a log, before mapping: what each reader returns.

A reader turns a file into :class:`Sources`: named :class:`Series` in the log's own
names and units, each on its own timestamps (a CAN message, an MCAP topic, an MDF
channel group) or row-aligned with the other columns of a table (CSV, Parquet), whose
time is itself a column. :func:`clutchcal.ingest.build.build_log` maps them onto the
canonical signals on one time base.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Series:
    """One source signal.

    Attributes
    ----------
    values : (n,) values in the source's own unit (float64)
    time : (n,) timestamps [s], or None when row-aligned with a table's time column
    unit : the unit the file states for it (DBC, MDF4), else None
    flag : the source is boolean (JSON or ROS 2 ``bool``)
    """

    values: np.ndarray
    time: np.ndarray | None = None
    unit: str | None = None
    flag: bool = False


@dataclass(frozen=True)
class Sources:
    """The named sources of one log file.

    Attributes
    ----------
    series : source name -> :class:`Series`
    path : the log file
    meta : facts about the file (``format``, ``sha256``, counts of what was skipped)
    aliases : other names a channel map may use for a source -> its name in
        ``series`` (CAN: ``BUS.MESSAGE.SIGNAL`` in a one-bus log, ``MESSAGE.SIGNAL``
        for a message only one of several buses carries); not listed as sources
    """

    series: Mapping[str, Series]
    path: str
    meta: Mapping[str, Any] = field(default_factory=dict)
    aliases: Mapping[str, str] = field(default_factory=dict)

    def has(self, name: str) -> bool:
        """True when ``name`` is a source or an alias of one."""
        return name in self.series or name in self.aliases

    def with_aliases(self, series: Mapping[str, Series] | None = None
                     ) -> dict[str, Series]:
        """``series`` (default: this log's), with every alias bound to its source."""
        out = dict(self.series if series is None else series)
        for alias, name in self.aliases.items():
            if name in out and alias not in out:
                out[alias] = out[name]
        return out

    @property
    def tabular(self) -> bool:
        """True when the sources are the columns of one table (time is a column)."""
        return any(s.time is None for s in self.series.values())


def leaf_name(name: str) -> str:
    """The last dotted component: ``EMS11.N`` -> ``N``, ``/topic.a.b`` -> ``b``."""
    return name.rsplit(".", 1)[-1]


def median_step(t: np.ndarray) -> float:
    """Median time step [s] of increasing timestamps (nan for fewer than two)."""
    return float(np.median(np.diff(t))) if t.shape[0] > 1 else float("nan")


def describe(series: Series, time: np.ndarray | None = None) -> dict[str, Any]:
    """Samples, rate, span of one source (``time`` for row-aligned series)."""
    t = series.time if series.time is not None else time
    v = series.values
    ok = np.isfinite(v)
    n = int(ok.sum())
    row = {"samples": n, "unit": series.unit or "", "rate_hz": float("nan"),
           "start_s": float("nan"), "stop_s": float("nan")}
    if t is not None and n:
        tt = t[ok]
        tt = tt[np.isfinite(tt)]
        if tt.size:
            tt = np.sort(tt)
            step = median_step(tt)
            row.update(start_s=float(tt[0]), stop_s=float(tt[-1]),
                       rate_hz=1.0 / step if step > 0 else float("nan"))
    return row
