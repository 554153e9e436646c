"""Training runs: the settings (`settings`), the loop (`trainer`), the run directory (`rundir`), progress
output and the command.

    python train.py --task land_case1          # or: python -m mjland.training --task land_case1

The names below load their module when first used (`train` and `TrainingDiverged` bring torch), so that
an env worker process, which imports `mjland.training.workers`, and the command's flag checks start
without torch.
"""

import importlib

_MODULES = {"RunSettings": "settings", "TrainingDiverged": "trainer", "train": "trainer"}
__all__ = list(_MODULES)


def __getattr__(name):
    if name in _MODULES:
        return getattr(importlib.import_module(f"mjland.training.{_MODULES[name]}"), name)
    raise AttributeError(f"module 'mjland.training' has no attribute {name!r}")
