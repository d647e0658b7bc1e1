"""Whole-log jobs for fleets: read a log, run the estimators, evaluate them.

Each job takes one log (a path, read where the job runs, or a
:class:`~clutchcal.signals.Log`) and returns a :class:`LogEstimate` (the estimates as a
frame, the metrics), so :func:`clutchcal.fleet.map_logs` can run it on local processes
or a dask cluster with only results crossing process boundaries; :func:`read_logs`
reads logs the same way for the commands that analyse them together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from clutchcal.calibration.file import Calibration
from clutchcal.fleet import map_logs
from clutchcal.ingest import prepare_inputs
from clutchcal.params import Params
from clutchcal.signals import Log

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd


@dataclass(frozen=True)
class LogEstimate:
    """What :func:`estimate_log` found for one log.

    Attributes
    ----------
    source : the log
    columns : ``time`` then one (n,) array per column of ``Estimates.to_dataframe``
      (write them with :func:`clutchcal.outputs.write_columns`; :attr:`frame` is the
      same as a DataFrame)
    metrics : RMS table against the log's reference, or None without one
    torque_constant, torque_constant_source : C_i used, and where it came from
    derivative : how the reverse path differentiated ("causal" or offline)
    notes : what the estimators said about this log
    """

    source: str
    columns: dict[str, np.ndarray]
    metrics: object | None
    torque_constant: float
    torque_constant_source: str
    derivative: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def frame(self) -> pd.DataFrame:
        """:attr:`columns` as a DataFrame (``Estimates.to_dataframe``)."""
        import pandas as pd

        return pd.DataFrame(self.columns)


def read_input(item: str | Path | Log, *, channel_map=None, dbc=(), params=None,
               rate: float | None = None) -> Log:
    """A log from a path (through the map) or as it is; errors name the file."""
    if isinstance(item, Log):
        return item
    from clutchcal.ingest import read_log_named

    return read_log_named(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)


def estimate_log(item: str | Path | Log, *, params: Params,
                 calibration: Calibration | None = None, only: Sequence[str] | None = None,
                 offline: bool = False, channel_map=None, dbc=(),
                 rate: float | None = None) -> LogEstimate:
    """Read one log, run :func:`~clutchcal.estimators.run_estimators`, evaluate."""
    from clutchcal.estimators import run_estimators
    from clutchcal.metrics import evaluate

    log = read_input(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)
    est = run_estimators(log, params, calibration=calibration, only=only, offline=offline)
    metrics = evaluate(log, est) if est.reference_name is not None else None
    return LogEstimate(log.source, {"time": est.time, **est.columns}, metrics, float(est.torque_constant),
                       str(est.torque_constant_source), str(est.derivative),
                       tuple(est.notes))


def estimate_logs(items: Sequence[str | Path | Log], *, params: Params,
                  calibration: Calibration | None = None, only: Sequence[str] | None = None,
                  offline: bool = False, channel_map=None, dbc=(), rate: float | None = None,
                  workers: int | None = None, scheduler: str | None = None
                  ) -> list[LogEstimate]:
    """:func:`estimate_log` over many logs, in input order (see :mod:`clutchcal.fleet`).

    The channel map and DBC files are parsed once here, not once per log.
    """
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(estimate_log, params=params, calibration=calibration, only=only,
                  offline=offline, channel_map=cmap, dbc=dbc, rate=rate)
    return map_logs(job, list(items), workers=workers, scheduler=scheduler)


def read_logs(items: Sequence[str | Path], *, channel_map=None, dbc=(), params=None,
              rate: float | None = None, workers: int | None = None,
              scheduler: str | None = None) -> list[Log]:
    """Read many logs, in parallel where asked (the logs themselves come back)."""
    cmap, dbc = prepare_inputs(channel_map, dbc)
    job = partial(read_input, channel_map=cmap, dbc=dbc, params=params, rate=rate)
    return map_logs(job, list(items), workers=workers, scheduler=scheduler)
