"""Layer 2, fitting: the generic least-squares fitter, measurement readers and system-free identification problems.

* :mod:`~prb_swim.fitting.fitter`: bounded least squares with multistart and confidence intervals
  (:func:`fit`, :class:`Parameter` -> :class:`FitResult` -> a fit record);
* :mod:`~prb_swim.fitting.intervals`: intervals for residuals correlated in time (sandwich
  covariance), profile likelihood inside the bounds, identifiability warnings;
* :mod:`~prb_swim.fitting.traces`: tracked tip traces (:func:`read_trace`, :func:`write_trace`) and
  their deflection signal;
* :mod:`~prb_swim.fitting.deflection`: joint stiffness and damping of a clamped strip from its free
  vibration (:func:`fit_deflection`).

Fitting imports only core and engine; the CLI (``prb-swim fit deflection``) is :mod:`prb_swim.cli.fit`,
the figure :mod:`prb_swim.media.deflection_plots`, the HTML report of every fit
:mod:`prb_swim.media.fit_report`.
"""
from prb_swim.fitting.deflection import DeflectionProblem, StripModel, fit_deflection, synthesize
from prb_swim.fitting.fitter import FitResult, Parameter, StartResult, covariance, fit, latin_hypercube
from prb_swim.fitting.traces import Deflection, Trace, deflection_signal, read_trace, write_trace

__all__ = ["fit", "Parameter", "FitResult", "StartResult", "covariance", "latin_hypercube", "Trace", "Deflection",
           "read_trace", "write_trace", "deflection_signal", "StripModel", "DeflectionProblem", "fit_deflection",
           "synthesize"]
