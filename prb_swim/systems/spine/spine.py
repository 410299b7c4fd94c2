"""Deprecated: the spine's old single module. Its contents moved into :mod:`prb_swim.systems.spine`
(statics, dynamics, studies, gantry); import from the package (``from prb_swim.systems import spine``).
Kept for one release so ``from prb_swim.systems.spine import spine`` still works."""
from prb_swim.systems.spine import *  # noqa: F401,F403
from prb_swim.systems.spine import __all__  # noqa: F401
