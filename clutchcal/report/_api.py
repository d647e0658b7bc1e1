"""The one place the report calls the estimators and the metrics.

Kept small on purpose: the report consumes :func:`clutchcal.estimators.run_estimators`
and :func:`clutchcal.metrics.evaluate` exactly as ``clutchcal estimate`` does, so its
tables agree with ``estimate --metrics``; only this module changes if their API does.
"""

from __future__ import annotations

import numpy as np

from clutchcal.errors import MissingSignalsError
from clutchcal.params import Params
from clutchcal.signals import Log


#: Logs longer than this (samples) leave out the Kalman filter and the smoother unless
#: asked for (all estimators together take ~7 s for 3.6 M samples, 1 h at 1 kHz).
KALMAN_AUTO_LIMIT = 20_000_000


def estimate(log: Log, params: Params, calibration=None, *, kalman: bool | None = None):
    """All estimators over ``log``; if the log lacks signals for some, the others.

    ``kalman``: also run the Kalman filter and RTS smoother (None: when the log has at
    most :data:`KALMAN_AUTO_LIMIT` samples). Returns ``(estimates, notes)``; ``notes``
    says which estimators were left out and why.
    """
    from clutchcal.estimators import ESTIMATORS, REQUIRES, run_estimators

    notes = []
    if kalman is None:
        kalman = len(log) <= KALMAN_AUTO_LIMIT
        if not kalman:
            notes.append(f"{log.source}: Kalman filter and RTS smoother left out "
                         f"({len(log)} samples > {KALMAN_AUTO_LIMIT}; --kalman includes "
                         "them)")
    extra = ("kalman", "smoother") if kalman else ()
    only = None if kalman else ESTIMATORS
    try:
        return run_estimators(log, params, calibration=calibration, only=only), notes
    except MissingSignalsError as e:
        ok = [k for k in ESTIMATORS if all(s in log for s in REQUIRES.get(k, ()))]
        if not ok:
            raise
        left = [k for k in ESTIMATORS if k not in ok]
        notes.append(f"{log.source}: left out {', '.join(left)} (missing "
                     f"{', '.join(e.missing)})")
        try:
            return run_estimators(log, params, calibration=calibration,
                                  only=ok + list(extra)), notes
        except MissingSignalsError:
            return run_estimators(log, params, calibration=calibration, only=ok), notes


def evaluate(log: Log, estimates, *, window=None, description=None):
    """The ``--metrics`` evaluation (:class:`clutchcal.metrics.Metrics`), on the given
    window (default: the metrics' own)."""
    from clutchcal.metrics import evaluate as _evaluate

    return _evaluate(log, estimates, window=window, description=description)


def window(log: Log) -> tuple[np.ndarray, str]:
    """The evaluation window the metrics use, and its description."""
    from clutchcal.metrics import default_window

    return default_window(log)
