"""The judge's verdict on a pass: metrics per estimator, parity, figures and an HTML page.

The one import for reports, re-exporting three modules of one idea each:

- :mod:`twinslam.compare.evaluation`: :func:`evaluate` turns a :class:`RunResult` into an
  :class:`Evaluation` (all numbers); :meth:`Evaluation.metrics` is ``metrics.json``, in which a
  value that cannot be known is ``None`` (JSON ``null``), never zero;
- :mod:`twinslam.compare.report_figures`: :func:`write_figures` draws the PNG figures;
- :mod:`twinslam.compare.report_html`: :func:`write_html` writes the page that shows them with
  every metric and the timing; it opens offline (no scripts, no remote resources).
"""

from __future__ import annotations

from twinslam.compare.evaluation import LABELS, EstimatorEvaluation, Evaluation, evaluate
from twinslam.compare.report_figures import COLOURS, FIGURES, write_figures
from twinslam.compare.report_html import METRIC_ROWS, write_html

__all__ = [
    "COLOURS",
    "FIGURES",
    "LABELS",
    "METRIC_ROWS",
    "EstimatorEvaluation",
    "Evaluation",
    "evaluate",
    "write_figures",
    "write_html",
]
