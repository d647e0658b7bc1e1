"""The report: RMS tables, figures and one self-contained HTML page.

``clutchcal report`` is :func:`build_report` then :func:`write_report`. The analysis
(:mod:`.compute`) and the tables (:mod:`.tables`) do not need matplotlib; the figures
(:mod:`.plots`, the only module of clutchcal that imports matplotlib, with the Agg
backend) are drawn by :func:`build_report`.
"""

from clutchcal.report.build import (MAX_EVENT_FIGURES, Report, build_report, prepare_dir,
                                    select_events, write_report)
from clutchcal.report.compute import ReportData, analyse

__all__ = ["Report", "ReportData", "analyse", "build_report", "write_report", "prepare_dir",
           "select_events", "MAX_EVENT_FIGURES"]
