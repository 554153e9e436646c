"""Training runs: the settings (`settings`), the loop (`trainer`), the run directory (`rundir`), progress
output and the command.

    python train.py --task land_case1          # or: python -m mjland.training --task land_case1

The names below load their module when first used (`train` and `TrainingDiverged` bring torch), so that
an env worker process, which imports `mjland.training.workers`, and the command's flag checks start
without torch.
"""

__all__ = ["RunSettings", "TrainingDiverged", "train"]


def __getattr__(name):
    if name == "RunSettings":
        from mjland.training.settings import RunSettings
        return RunSettings
    if name in __all__:
        from mjland.training import trainer
        return getattr(trainer, name)
    raise AttributeError(f"module 'mjland.training' has no attribute {name!r}")
