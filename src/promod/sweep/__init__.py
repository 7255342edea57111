"""Setup studies: many setups driven by ProMoD, on a local process pool or a Ray cluster.

`load_setups` reads the setups (a preset plus overrides, or a grid), `sweep_tasks` makes one
task per setup, `run_sweep` runs those not yet done and writes the results table and the
sensitivity plots (`promod sweep`).
"""

from promod.sweep.engine import RESULTS_FILE, ranking, read_results, run_sweep, sweep_tasks
from promod.sweep.runner import SetupTask, corners_of, run_setup
from promod.sweep.setups import SetupSpec, SweepSetups, effective_value, load_setups, setup_params

__all__ = [
    "RESULTS_FILE",
    "SetupSpec",
    "SetupTask",
    "SweepSetups",
    "corners_of",
    "effective_value",
    "load_setups",
    "ranking",
    "read_results",
    "run_setup",
    "run_sweep",
    "setup_params",
    "sweep_tasks",
]
