"""Layer 0, core: what every other layer stands on. Imports nothing from prb_swim above it.

* :mod:`~prb_swim.core.errors`: the error types (``InputError`` and ``SpecError``: exit 2;
  ``SimulationDiverged``: exit 3) and checks shared by every layer;
* :mod:`~prb_swim.core.io`: atomic output (write to a temporary file, rename) and the package paths;
* :mod:`~prb_swim.core.tables`: the one CSV table reader and writer;
* :mod:`~prb_swim.core.records`: fit-record files (JSON, versioned schema);
* :mod:`~prb_swim.core.pool`: the one process pool (spawned workers, clean cancellation);
* :mod:`~prb_swim.core.version`: the package version.
"""
from prb_swim.core.errors import InputError, PrbSwimError, SimulationDiverged, SpecError
from prb_swim.core.pool import Pool, parallel_map
from prb_swim.core.tables import Table, read_table, write_table
from prb_swim.core.version import __version__

__all__ = ["InputError", "PrbSwimError", "SimulationDiverged", "SpecError", "Pool", "parallel_map", "Table",
           "read_table", "write_table", "__version__"]
