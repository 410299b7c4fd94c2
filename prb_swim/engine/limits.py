"""The input-limits policy of the spec layer: the largest model, run and number prb_swim accepts.

Every bound here is checked while a spec is validated (:mod:`prb_swim.engine.spec`), before MuJoCo
is touched, and every violation is a :class:`~prb_swim.core.errors.SpecError` naming the key:

* a number must be finite and, unless it is 0, between :data:`MIN_MAGNITUDE` and
  :data:`MAX_MAGNITUDE` in size, so its squares, cubes and fourth powers (second moments of area,
  inertias, volumes) stay finite and non-zero in double precision and in MuJoCo's compiler
  (``1e300`` overflows ``d**4``; ``1e-300`` underflows to a zero mass);
* an integer at most :data:`MAX_INTEGER`; a rod at most :data:`MAX_LINKS` links in all (MuJoCo's
  compiler refuses deeper chains after minutes of work, and crashed near 1e5);
* a run at most :data:`MAX_STEPS` steps (``duration / timestep``: the motor's targets are one array
  over every step) and :data:`MAX_SAMPLES` samples (``duration x sample_rate``), at least 2 of each;
  the message gives the memory the run would take.

File-level limits (regular files only, size, nesting depth) are :mod:`prb_swim.core.io`'s.
"""
from __future__ import annotations

import math

from prb_swim.core.errors import SpecError

__all__ = ["MAX_MAGNITUDE", "MIN_MAGNITUDE", "MAX_INTEGER", "MAX_LINKS", "MAX_STEPS", "MAX_SAMPLES",
           "MAX_SIZE", "SIZE_NAMES", "check_magnitude", "check_size", "check_integer", "check_links", "check_run", "human_bytes"]

#: Largest size of a spec number (SI). 1e24 cubed is 1e72, its fourth power 1e96: finite.
MAX_MAGNITUDE = 1e24
#: Smallest size of a non-zero spec number (SI). 1e-24 to the fourth is 1e-96: not zero.
MIN_MAGNITUDE = 1e-24
#: Largest body dimension (length, diameter, width, thickness, radius) [m]. The swimmers modelled here
#: are centimetres to metres; MuJoCo's compiler fails on a 1e6 m head beside a 0.1 m rod (measured:
#: "Inertia matrix is too close to singular ... at link_16"), an error it reports on the rod, not on
#: the key that caused it. A bound on sizes names the key instead.
MAX_SIZE = 1e3
#: Spec keys (their last part) that are body dimensions in metres.
SIZE_NAMES = frozenset({"length", "diameter", "width", "thickness", "radius", "height"})
#: Largest integer in a spec (links, joints, cycles, quadrature points...).
MAX_INTEGER = 1_000_000
#: Most links a rod may have, over all its segments. MuJoCo 3/4's compiler refuses a chain deeper than
#: about 1,020 bodies ("depth limit exceeded in signature computation", measured: 2,000 links fail
#: after 80 s, 1,000 build in 40 s on a loaded 2-core machine); beyond that it used to crash (1e5).
MAX_LINKS = 1000
#: Most integration steps of one run (duration / timestep).
MAX_STEPS = 50_000_000
#: Most trajectory samples of one run (duration x sample_rate).
MAX_SAMPLES = 10_000_000


def human_bytes(n: float) -> str:
    """``n`` bytes as "1.4 PiB"."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def check_magnitude(key: str, v: float) -> float:
    """``v`` if 0 or MIN_MAGNITUDE <= |v| <= MAX_MAGNITUDE, else SpecError naming ``key``."""
    if v != 0.0 and not (MIN_MAGNITUDE <= abs(v) <= MAX_MAGNITUDE):
        raise SpecError(key, f"{v:g} is out of range: a spec number is 0 or between {MIN_MAGNITUDE:g} "
                             f"and {MAX_MAGNITUDE:g} in size (SI units)")
    return v


def check_size(key: str, v: float) -> float:
    """``v`` unless ``key`` names a body dimension (its last part in SIZE_NAMES) above MAX_SIZE [m]."""
    if key.rsplit(".", 1)[-1] in SIZE_NAMES and abs(v) > MAX_SIZE:
        raise SpecError(key, f"{v:g} m is larger than the {MAX_SIZE:g} m prb_swim models (a body dimension)")
    return v


def check_integer(key: str, v: int, maximum: int = MAX_INTEGER) -> int:
    if v > maximum:
        raise SpecError(key, f"must be at most {maximum}, got {v if v < 10 ** 30 else f'{float(v):.3g}'}")
    return v


def check_links(key: str, total: int) -> None:
    """SpecError naming ``key`` when a rod has more than MAX_LINKS links in all."""
    if total > MAX_LINKS:
        raise SpecError(key, f"{total} links in all, more than the {MAX_LINKS} prb_swim builds")


def check_run(duration: float, timestep: float, sample_rate: float, *, columns: int = 64,
              keys=("simulation.duration", "simulation.timestep", "simulation.sample_rate")) -> None:
    """SpecError naming the key when a run of ``duration`` [s] at ``timestep`` [s], sampled at
    ``sample_rate`` [Hz] with ``columns`` numbers a sample, has too many or too few steps or samples.

    ``keys`` name duration, timestep and sample rate in messages (the CLI's flags may be added)."""
    kd, kt, ks = keys
    steps = duration / timestep
    if not math.isfinite(steps) or steps > MAX_STEPS:
        # blame the one outside its usual range: a step below a microsecond, else a long duration
        raise SpecError(kt if timestep < 1e-6 or duration < 1.0 else kd,
                        f"{duration:g} s at a timestep of {timestep:g} s is {steps:.3g} steps, more than the "
                        f"{MAX_STEPS:g} allowed (the motor targets alone would take {human_bytes(8 * steps)})")
    if steps < 2 - 1e-9:
        raise SpecError(kt, f"{timestep:g} s is longer than half the duration ({kd} = {duration:g} s): a run "
                            "needs at least 2 steps")
    samples = duration * sample_rate
    if not math.isfinite(samples) or samples > MAX_SAMPLES:
        raise SpecError(ks if sample_rate > 1e6 or duration < 1.0 else kd,
                        f"{duration:g} s at {sample_rate:g} Hz is {samples:.3g} samples, more than the "
                        f"{MAX_SAMPLES:g} allowed (the trajectory would take {human_bytes(8.0 * columns * samples)})")
    if samples < 1 - 1e-9:
        raise SpecError(ks, f"{sample_rate:g} Hz samples {kd} = {duration:g} s fewer than 2 times "
                            "(t = 0 and the end); raise the sample rate or the duration")
