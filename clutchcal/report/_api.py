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


def estimate(log: Log, params: Params, calibration=None):
    """All estimators over ``log``; if the log lacks signals for some, the others.

    Returns ``(estimates, notes)``; ``notes`` says which estimators were left out.
    """
    from clutchcal.estimators import ESTIMATORS, REQUIRES, run_estimators

    try:
        return run_estimators(log, params, calibration=calibration), []
    except MissingSignalsError as e:
        ok = [k for k in ESTIMATORS if all(s in log for s in REQUIRES.get(k, ()))]
        if not ok:
            raise
        left = [k for k in ESTIMATORS if k not in ok]
        note = (f"{log.source}: left out {', '.join(left)} (missing "
                f"{', '.join(e.missing)})")
        return run_estimators(log, params, calibration=calibration, only=ok), [note]


def evaluate(log: Log, estimates):
    """The ``--metrics`` evaluation (:class:`clutchcal.metrics.Metrics`)."""
    from clutchcal.metrics import evaluate as _evaluate

    return _evaluate(log, estimates)


def window(log: Log) -> tuple[np.ndarray, str]:
    """The evaluation window the metrics use, and its description."""
    from clutchcal.metrics import default_window

    return default_window(log)
