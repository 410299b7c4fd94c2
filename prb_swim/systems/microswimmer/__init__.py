"""The one-point-actuated microswimmer and its design study (002).

- :mod:`.swimmer`: the swimmer spec, its tail and motor, the two runs of a design point (head clamped:
  thrust; head on a slide: speed and power) and 002's performance indices (the sweep evaluator
  :func:`evaluate_point`, whose index names are :data:`METRICS`);
- :mod:`.report`: the study's results against the paper (Table 3 guidelines, trends, drag laws), as
  text and CSV (its markdown pieces in :mod:`.text`). Its figures live in
  :mod:`prb_swim.media.microswimmer_plots`, its command line in :mod:`prb_swim.cli.microswimmer`;
- :mod:`.comparison`: ranks with exact ties, shortfalls and the 1 % tolerance that judge the paper's picks;
- :mod:`.theory`: the linear theory of the angle-driven tail (uniform and piecewise stiffness), its
  optimum sperm number and the sperm numbers of the study's tails.
"""
from . import comparison, report, swimmer, theory
from .report import (
    Reproduction, ResultsTable, compare_guidelines, drag_comparison, guidelines, read_results, report_text,
    reproduce, table_csv, trends,
)
from .swimmer import (
    METRICS, STUDY, STUDY_BW90, STUDY_STOKES, Run, SwimmerSpec, build_model, evaluate, evaluate_point, indices,
    is_swimmer_spec, load_swimmer, parse_swimmer, rod_spec, run_point,
)

__all__ = [
    "comparison", "report", "swimmer", "theory",
    "Reproduction", "ResultsTable", "compare_guidelines", "drag_comparison", "guidelines", "read_results",
    "report_text", "reproduce", "table_csv", "trends",
    "METRICS", "STUDY", "STUDY_BW90", "STUDY_STOKES", "Run", "SwimmerSpec", "build_model", "evaluate", "evaluate_point",
    "indices", "is_swimmer_spec", "load_swimmer", "parse_swimmer", "rod_spec", "run_point",
]
