"""The one stepping loop and its one divergence rule.

Every place prb_swim advances MuJoCo (``simulate``, the vehicle, rendering, the batched path) uses
:class:`Guard` for the rule and :func:`advance` (or its own recording loop around
:meth:`Guard.check`) for the loop. The rule: a run has diverged when, since the guard started,

* MuJoCo raised one of :data:`WARNINGS` (bad qacc/qpos/qvel, bad inertia), named with MuJoCo's text;
* the state holds a NaN or an infinity;
* any generalised speed exceeds :data:`MAX_SPEED` (an energy blow-up no swimmer reaches);
* MuJoCo reset the state (its time went backwards).

It is raised as :class:`~prb_swim.core.errors.SimulationDiverged` naming the simulated time and the
warning, with a hint: a smaller timestep and the model's own stable-step estimate.
"""
from __future__ import annotations

import contextlib
import math

import mujoco
import numpy as np

from prb_swim.core.errors import SimulationDiverged
from prb_swim.engine.stability import stable_timestep

__all__ = ["WARNINGS", "MAX_SPEED", "Guard", "guarded", "advance", "hint", "warnings_to"]

WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_INERTIA")
MAX_SPEED = 1e5  # [m/s or rad/s]: no physical swimmer gets near; beyond it the run has blown up
_WARN_IDX = [int(getattr(mujoco.mjtWarning, w)) for w in WARNINGS]


def hint(dt: float, model=None) -> str:
    """The divergence hint: a quarter of ``dt`` [s], and the stable-step limit of ``model`` if known."""
    msg = f"try a smaller timestep, e.g. --timestep {dt / 4:.3g}"
    if model is not None:
        try:
            lim = stable_timestep(model, 1.0)
            if math.isfinite(lim):
                msg += f" (the stiffest undamped mode needs dt < {lim:.3g} s; it shrinks as 1/links^2)"
        except Exception:  # the hint must never mask the divergence itself
            pass
    return msg


@contextlib.contextmanager
def warnings_to(sink):
    """Route MuJoCo's warning text to ``sink`` (instead of stderr) inside the block."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(sink)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


class Guard:
    """The divergence rule for one ``(model, data)`` pair, counted from when the guard was made.

    ``messages`` collects MuJoCo's warning text while the guard is active (see :func:`guarded`).
    ``qpos_slice``/``qvel_slice`` (optional) restrict the finite/speed checks to part of the state.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, hint_model=None):
        self.model, self.data = model, data
        self.messages: list[str] = []
        self.counts0 = [int(data.warning[w].number) for w in _WARN_IDX]
        self._hint_model = model if hint_model is None else hint_model
        # live views of the data's fixed buffers, taken once (each attribute access costs ~0.5 us)
        self._numbers = data.warning.number
        self._qpos, self._qvel = data.qpos, data.qvel
        self._watch = list(zip(_WARN_IDX, self.counts0))

    def hint(self) -> str:
        return hint(self.model.opt.timestep, self._hint_model)

    def warning(self) -> str | None:
        """The first MuJoCo warning raised since the guard started, with its text, or None."""
        numbers = self._numbers
        for w, n0 in self._watch:
            if numbers[w] > n0:
                text = self.messages[-1].split(". The simulation")[0].strip() if self.messages else ""
                return f"{mujoco.mjtWarning(w).name}: {text}".rstrip(": ")
        return None

    def problem(self) -> str | None:
        """Why the current state has diverged, or None."""
        bad = self.warning()
        if bad is not None:
            return bad
        qvel = self._qvel
        if not math.isfinite(float(self._qpos.sum()) + float(qvel.sum())):
            return "NaN in the state"
        # |v| <= MAX_SPEED bounds every speed; only above it is the exact max needed
        if self.model.nv and float(qvel @ qvel) > MAX_SPEED * MAX_SPEED and float(np.abs(qvel).max()) > MAX_SPEED:
            return f"speed above {MAX_SPEED:g} (energy blow-up)"
        return None

    def check(self, t: float | None = None) -> None:
        """Raise :class:`SimulationDiverged` at time ``t`` (default: the data's) if the run diverged."""
        bad = self.problem()
        if bad is not None:
            raise SimulationDiverged(self.data.time if t is None else t, bad, self.hint())

    def reset_seen(self, t_before: float, steps: int = 1) -> None:
        """Raise if MuJoCo reset the state during the ``steps`` steps that started at ``t_before``
        (its time then restarted at 0: it ends below ``t_before``, or for several steps below
        ``t_before + (steps - 1/2) dt``)."""
        limit = t_before if steps <= 1 else t_before + (steps - 0.5) * self.model.opt.timestep
        if self.data.time < limit:
            self.check(t_before)
            raise SimulationDiverged(t_before, "MuJoCo reset the simulation", self.hint())


@contextlib.contextmanager
def guarded(model: mujoco.MjModel, data: mujoco.MjData, *, hint_model=None):
    """A :class:`Guard` for the block, with MuJoCo's warning text routed into it."""
    guard = Guard(model, data, hint_model=hint_model)
    with warnings_to(guard.messages.append):
        yield guard


def advance(model: mujoco.MjModel, data: mujoco.MjData, n_steps: int, *, guard: Guard,
            before_step=None, check_every: int = 1) -> None:
    """``n_steps`` MuJoCo steps under ``guard``; ``before_step(model, data)`` is called before each.

    Divergence is checked every ``check_every`` steps and after the last one. Without a
    ``before_step`` the steps are taken ``check_every`` at a time by MuJoCo itself."""
    done = 0
    while done < n_steps:
        n = min(check_every, n_steps - done)
        t_before = data.time
        if before_step is None:
            mujoco.mj_step(model, data, n)
        else:
            for _ in range(n):
                before_step(model, data)
                mujoco.mj_step(model, data)
        guard.reset_seen(t_before)
        guard.check()
        done += n
