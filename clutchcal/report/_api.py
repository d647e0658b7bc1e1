"""How the report runs the estimators: all rows the log's signals allow, in one call.

The report consumes :func:`clutchcal.estimators.run_estimators` and
:func:`clutchcal.metrics.evaluate` exactly as ``clutchcal estimate`` does, so its tables
agree with ``estimate --metrics``.
"""

from __future__ import annotations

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
    ok = [k for k in ESTIMATORS + extra if all(s in log for s in REQUIRES[k])]
    left = [k for k in ESTIMATORS + extra if k not in ok]
    if not left:   # every row: Kalman failures are then a warning, not the report's end
        return run_estimators(log, params, calibration=calibration,
                              only=None if kalman else ESTIMATORS), notes
    if not any(k in ok for k in ESTIMATORS):
        run_estimators(log, params, calibration=calibration)   # raises, naming them all
    missing = sorted({s for k in left for s in REQUIRES[k] if s not in log})
    notes.append(f"{log.source}: left out {', '.join(left)} (missing {', '.join(missing)})")
    return run_estimators(log, params, calibration=calibration, only=ok), notes
