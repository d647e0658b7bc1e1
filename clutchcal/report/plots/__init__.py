"""The report's figures (matplotlib, Agg backend; the only matplotlib user of clutchcal).

Every function returns a :class:`matplotlib.figure.Figure` sized for an A4 page
(7.5 in wide) and leaves saving to the caller (:func:`save`). Colours come from
:mod:`clutchcal.report.style`, one per estimator in every figure. Long logs are drawn
through a min/max envelope (:func:`~.base.envelope`) that covers every sample, so a
1 h log at 1 kHz plots as fast as a short one and no peak is lost; lines break at
the gaps between a log's segments.

By concern:

- :mod:`.base`: figure style, the envelope, mode bands, segment breaks, legends, saving;
- :mod:`.drive`: the overview of a whole drive (the paper's Figs 3 and 7);
- :mod:`.events`: estimator comparisons per event (Figs 4-6, 9-12), error histograms,
  RMS per event type;
- :mod:`.calibration`: the C_i trajectory and the torque-sensor inertia fit (Fig. 8).
"""

from clutchcal.report.plots.base import BINS, WIDTH, envelope, envelope_bins, save
from clutchcal.report.plots.calibration import sensor_fit_figure, torque_constant_figure
from clutchcal.report.plots.drive import overview
from clutchcal.report.plots.events import (EVENT_ESTIMATORS, error_histograms,
                                           event_figure, event_window, rms_by_event)

__all__ = ["BINS", "WIDTH", "envelope", "envelope_bins", "save", "overview",
           "event_figure", "event_window", "EVENT_ESTIMATORS", "error_histograms",
           "rms_by_event", "torque_constant_figure", "sensor_fit_figure"]
