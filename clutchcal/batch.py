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

import pandas as pd

from clutchcal.calibration.file import Calibration
from clutchcal.fleet import map_logs
from clutchcal.ingest import prepare_inputs
from clutchcal.params import Params
from clutchcal.signals import Log


@dataclass(frozen=True)
class LogEstimate:
    """What :func:`estimate_log` found for one log.

    Attributes
    ----------
    source : the log
    frame : time and one column per estimate (``Estimates.to_dataframe``)
    metrics : RMS table against the log's reference, or None without one
    torque_constant, torque_constant_source : C_i used, and where it came from
    derivative : how the reverse path differentiated ("causal" or offline)
    notes : what the estimators said about this log
    left_out : estimator -> why it was not run (without ``only``)
    """

    source: str
    frame: pd.DataFrame
    metrics: object | None
    torque_constant: float
    torque_constant_source: str
    derivative: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    left_out: dict[str, str] = field(default_factory=dict)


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
    """Read one log, run the estimators, evaluate.

    Without ``only``: every estimator the log's signals allow
    (:func:`~clutchcal.estimators.available.run_available`; the others are named in
    ``notes`` and ``left_out``); with ``only``: those
    (:func:`~clutchcal.estimators.run_estimators`; a missing signal is an error).
    """
    from clutchcal.estimators import run_estimators
    from clutchcal.metrics import evaluate

    log = read_input(item, channel_map=channel_map, dbc=dbc, params=params, rate=rate)
    if only is None:     # what the log allows, the rest named with the reason
        from clutchcal.estimators.available import run_available

        est, notes = run_available(log, params, calibration, offline=offline)
    else:                # asked for explicitly: a missing signal is an error
        est, notes = run_estimators(log, params, calibration=calibration, only=only,
                                    offline=offline), []
    metrics = evaluate(log, est) if est.reference_name is not None else None
    return LogEstimate(log.source, est.to_dataframe(), metrics, float(est.torque_constant),
                       str(est.torque_constant_source), str(est.derivative),
                       tuple(notes) + tuple(est.notes),
                       dict(est.meta.get("left_out", {})))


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
