"""The plain rod system (``system = "rod"`` in a sweep): any rod spec, simulated and reduced to
speed, thrust, power and tip amplitude."""
from __future__ import annotations

import math

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.engine import metrics
from prb_swim.engine.simulate import simulate
from prb_swim.engine.spec import load_spec, overrides_for

__all__ = ["evaluate_rod", "rod_metrics", "motor_frequency", "METRICS"]

#: What :func:`evaluate_rod` returns.
METRICS = ("speed", "thrust", "power", "tip_amplitude")


def motor_frequency(spec) -> float | None:
    """The motor's cycle frequency [Hz]: a position servo's waveform frequency, a velocity motor's
    turns per second; None without a periodic drive (no motor, torque control, zero frequency)."""
    mot = spec.motor
    if mot is None:
        return None
    if mot.control == "position":
        f = mot.frequency
    elif mot.control == "velocity":
        f = abs(mot.speed) / (2 * math.pi)
    else:
        f = 0.0
    return f if f > 0 else None


def evaluate_rod(base: str, values: dict) -> dict:
    """The evaluator of a rod spec (``system = "rod"``): apply ``values`` as overrides, simulate for
    the spec's ``simulation.duration`` and reduce the second half of the run to:

    - ``speed`` [m/s]: forward (head-first, -x) speed of the head or carriage, the regression slope
      of its position along -x (:func:`prb_swim.engine.metrics.forward_speed`, the one speed
      metric); 0 on a fixed mount. (A rod's rest axis runs
      along +x from its base, so forward is -x: the way positive ``thrust`` pushes.)
    - ``thrust`` [N]: mean of -base_force_x (the force the rod pushes its holder forward with),
      over whole motor cycles (:func:`prb_swim.engine.metrics.cycle_mean`), else the plain time mean.
    - ``power`` [W]: mean motor power, over whole motor cycles (else the time mean).
    - ``tip_amplitude`` [m]: half the peak-to-peak excursion of the tip in y and in z, the larger.

    Raises InputError when the second half holds no whole motor cycle (run longer), SpecError for a
    bad override, SimulationDiverged: the sweep records these as the point's error.
    """
    spec = load_spec(base, overrides_for(values))
    return rod_metrics(spec, simulate(spec))




def rod_metrics(spec, tr) -> dict:
    """The ``rod`` evaluator's metrics (see :func:`evaluate_rod`) of a run ``tr``
    (:class:`~prb_swim.engine.simulate.Trajectory`) of ``spec``: the same reduction for the serial and the
    batched paths."""
    t = tr.t
    t0, t1 = float(t[0] + (t[-1] - t[0]) / 2.0), float(t[-1])
    half = t >= t0 - 1e-12
    freq = motor_frequency(spec)

    def mean(x):
        if freq is not None:
            return float(metrics.cycle_mean(t, x, freq, t0))
        th, xh = t[half], np.asarray(x, float)[half]
        if len(th) < 2 or th[-1] <= th[0]:
            raise InputError("simulation.duration: too short to average over its second half")
        return float(np.trapezoid(xh, th) / (th[-1] - th[0]))

    speed, _ = metrics.forward_speed(t, tr.head_pos, window=(t0, t1))
    tip = tr.tip_pos[half]
    amp = 0.5 * max(float(np.ptp(tip[:, 1])), float(np.ptp(tip[:, 2])))
    return {"speed": speed, "thrust": mean(-tr.base_force[:, 0]),
            "power": mean(tr.motor_power), "tip_amplitude": amp}
