"""The soft-sphere cross-checks of the EDMD engine, LAMMPS and LIGGGHTS (imports edmd and analysis).

Modules:

* :mod:`validation.lammps_runtime` -- loads MPICH, imports LAMMPS, opens instances;
  :class:`LammpsError`, :class:`LammpsUnavailableError`, :class:`LammpsPackageError`.
* :mod:`validation.lammps_scene` -- the scene's ``[lammps]`` table
  (:func:`validate_lammps_table`, :func:`lammps_setup`), the timestep guard.
* :mod:`validation.contact` -- Hertz/Hooke contact time, stiffness, overlap in closed form.
* :mod:`validation.lammps_data` -- LAMMPS data files from prepared beds.
* :mod:`validation.lammps_engine` -- one replica through LAMMPS (:func:`run_lammps_taps`).
* :mod:`validation.calibration` -- restitution and bounce-height calibration.
* :mod:`validation.lammps_adapter` -- the LAMMPS engine (an :class:`edmd.engines.Engine`,
  run by ``edmd.ensemble.run_ensemble`` on the executors of :mod:`edmd.executors` or as
  ``-partition`` worlds, :class:`validation.lammps_partition.PartitionExecutor`).
* :mod:`validation.liggghts_scene` -- the scene's ``[liggghts]`` table (``[lammps]``'s contact
  keys, Poisson's ratio, timeout; :func:`liggghts_setup` falls back on ``[lammps]``).
* :mod:`validation.liggghts_engine` -- one replica through LIGGGHTS 3.8;
  :mod:`validation.liggghts_adapter` -- the LIGGGHTS engine.
* :mod:`validation.compare` -- engine-vs-engine report; :mod:`validation.structure` --
  g(r) (MDAnalysis) and phi(z) from snapshots.
* :mod:`validation.sweep` -- the measured speed/accuracy grid and its Pareto front.
* :mod:`validation.demo` -- the demo's LAMMPS leg.

Importing this package does not load LAMMPS; opening the first instance does.
"""

from .lammps_data import read_data_file, write_data_file
from .lammps_engine import (LammpsReplica, LammpsTapSeries, OverlapGuardError, export_bed,
                            run_lammps_taps)
from .lammps_runtime import (LammpsError, LammpsPackageError, LammpsUnavailableError,
                             open_lammps)
from .lammps_scene import (LammpsParams, LammpsSceneError, LammpsSetup, TimestepGuardError,
                           check_timestep, lammps_setup, validate_lammps_table)

__all__ = [
    "LammpsError", "LammpsPackageError", "LammpsUnavailableError", "open_lammps",
    "LammpsParams", "LammpsSceneError", "TimestepGuardError", "LammpsSetup",
    "validate_lammps_table", "check_timestep", "lammps_setup",
    "write_data_file", "read_data_file",
    "LammpsReplica", "LammpsTapSeries", "OverlapGuardError", "run_lammps_taps", "export_bed",
]
