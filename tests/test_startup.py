"""Start-up cost: what importing the package (a CLI command, a spawned pool worker) pulls in.

Spawned sweep workers re-run the ``prb-swim`` script's imports (``prb_swim.cli.main``) and then
unpickle their task (``prb_swim.scale.executors``), so every heavy third-party module imported at a
module's top is paid once per worker before its first point. The rare paths import theirs when used.
"""
import json
import math
import subprocess
import sys

import pytest
import scipy.stats

from prb_swim.fitting.fitter import t_quantile

#: third-party modules no package import may load (each 0.1-0.9 s); numba.np.arraymath is what numba
#: loads (with scipy.linalg) when its first compiled function is loaded, which import must not do
HEAVY = ("scipy.stats", "scipy.signal", "scipy.optimize", "scipy.interpolate", "scipy.sparse", "scipy.linalg",
         "matplotlib", "dm_control", "distributed", "cv2", "numba.np.arraymath")


def test_package_import_loads_no_heavy_module():
    code = ("import sys, json; import prb_swim.cli.main, prb_swim.scale.executors; "
            "from prb_swim.systems.microswimmer import swimmer; "
            f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


@pytest.mark.parametrize("p", [0.95, 0.975, 0.5, 0.01])
@pytest.mark.parametrize("dof", [1, 2, 3, 7.5, 30, 1000])
def test_t_quantile_is_scipy_stats_t_ppf(p, dof):
    got = t_quantile(p, dof)
    assert got == float(scipy.stats.t.ppf(p, dof))          # bitwise: the same special function
    assert math.isfinite(got)
