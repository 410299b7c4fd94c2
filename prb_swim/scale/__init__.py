"""Layer 4, scale: design sweeps, results files and executors (process, batch, dask).

- designs: the sweep file (:func:`load_sweep`, :func:`parse_sweep` -> :class:`Sweep`) and its points
  (:func:`design_points`: grid, Latin hypercube, random);
- results: the results CSV, rewritten atomically as points complete, and the resume
  (:class:`Results`, :func:`read_results`);
- evaluators: a sweep's ``system`` -> its evaluator (:func:`resolve_system`, :func:`run_point`);
- executors (process, dask) and batch_executor (points of one model structure stepped together);
- sweep: :func:`run_sweep` (a sweep file into a results CSV) and :func:`sweep`, the Python table API
  (``prb_swim.scale.sweep`` is that module, and calling it calls the function).
"""
from prb_swim.scale import sweep  # the module; callable: sweep(spec, grid, metrics, ...) -> SweepTable
from prb_swim.scale.batch_executor import evaluate as evaluate_batch, plan as plan_batch
from prb_swim.scale.designs import (DESIGNS, POINT_COLUMN, TAIL_COLUMNS, Axis, Sweep, design_points, load_sweep,
                                    parse_sweep, point_values)
from prb_swim.scale.evaluators import batchable, import_evaluator, resolve_system, run_point
from prb_swim.scale.executors import EXECUTORS
from prb_swim.scale.results import Results, read_results
from prb_swim.scale.sweep import SweepTable, run_sweep

__all__ = ["sweep", "run_sweep", "SweepTable", "Sweep", "Axis", "load_sweep", "parse_sweep", "design_points",
           "point_values", "Results", "read_results", "resolve_system", "import_evaluator", "batchable",
           "run_point", "plan_batch", "evaluate_batch", "DESIGNS", "EXECUTORS", "POINT_COLUMN", "TAIL_COLUMNS"]
