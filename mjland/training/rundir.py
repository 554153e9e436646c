"""A run directory: one training process at a time, its record, its log, and nothing half-done.

A run directory holds:
  run.lock          the lock of the process that trains in it (an OS lock: it dies with the process);
  flags.json        the run's settings, agent config, library versions, code commit and machine, and a
                    line per resume;
  metrics.csv       step, updates, wall_s, name, value (the same scalars as TensorBoard);
  events.*          TensorBoard scalars;
  checkpoint.pt, replay-<step>.npz, demos.npz   what `--resume` needs (not with `--noresume_files`);
  policy.pt         the run's result: the actor of the best validation (see `mjland.training.trainer`);
  policy_last.pt    the actor when the run ended.

Rules: a fresh start refuses a directory holding a checkpoint (that needs `--resume`) or files that are
not a run's; a killed run's leftovers without a checkpoint are removed first, each named. A resume
checks everything before it changes any file.
"""

import csv
import dataclasses
import fcntl
import glob
import json
import os
import platform
import subprocess
from importlib import metadata

from mjland.files import atomic_write, atomic_write_json, read_json

LOCK = "run.lock"
FLAGS = "flags.json"
METRICS = "metrics.csv"
CHECKPOINT = "checkpoint.pt"
DEMOS = "demos.npz"
RESULT = "policy.pt"
LAST = "policy_last.pt"
# What a run writes (glob patterns): a killed run's leftovers, removed by a fresh start.
RUN_FILES = (FLAGS, METRICS, "events.out.tfevents.*", CHECKPOINT, DEMOS, "replay-*.npz", RESULT, LAST, "*.tmp")
CODE_FILES = ("*.py", "*.xml", "*.toml")   # git pathspecs: what a run's behaviour depends on


class RunDirectoryInUse(ValueError):
    """Another process holds the run directory's lock."""


class RunDirectory:
    """The run directory `path`, locked for this process from `acquire()` to `release()`.

    Args:
      path: the directory (created by `acquire` when absent).
    """

    def __init__(self, path: str):
        self.path = os.fspath(path)
        self._lock = None

    def file(self, name: str) -> str:
        return os.path.join(self.path, name)

    # -- the lock ---------------------------------------------------------------------------------
    def acquire(self) -> None:
        """Creates the directory if needed and takes its exclusive lock, or raises RunDirectoryInUse
        naming the process that holds it."""
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise ValueError(f"{self.path}: is a file, not a run directory")
        os.makedirs(self.path, exist_ok=True)
        lock = open(self.file(LOCK), "a+")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "unknown"
            lock.close()
            raise RunDirectoryInUse(f"{self.path} is in use by another training process (PID {holder}); "
                                    "wait for it to end or choose another --logdir") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        self._lock = lock

    def release(self) -> None:
        if self._lock is not None:
            self._lock.close()   # closing the file drops the lock
            self._lock = None

    # -- what is there --------------------------------------------------------------------------
    def has_checkpoint(self) -> bool:
        return os.path.exists(self.file(CHECKPOINT))

    def leftovers(self) -> list:
        """The run files present (sorted names), as a killed or finished run leaves them."""
        return sorted({os.path.basename(p) for pattern in RUN_FILES for p in glob.glob(self.file(pattern))})

    def foreign(self) -> list:
        """Names in the directory that no run writes."""
        ours = set(self.leftovers()) | {LOCK}
        return sorted(name for name in os.listdir(self.path) if name not in ours)

    def prepare_fresh(self, record: dict) -> list:
        """Readies the locked directory for a new run and writes its flags.json; returns the names of
        the leftovers of a killed run it removed.

        Args:
          record: what flags.json holds (settings, config, ...); `versions()` is added.
        """
        if self.has_checkpoint():
            raise ValueError(f"{self.path} already holds a run with a checkpoint: pass --resume to continue it "
                             "or choose another --logdir")
        foreign = self.foreign()
        if foreign:
            raise ValueError(f"{self.path} holds files that are not a run's ({', '.join(foreign[:5])}"
                             f"{', ...' if len(foreign) > 5 else ''}): choose an empty or new --logdir")
        removed = self.leftovers()
        for name in removed:
            os.remove(self.file(name))
        atomic_write_json(dict(record, versions=versions()), self.file(FLAGS))
        return removed

    def remove_orphans(self, replay_file: str) -> list:
        """Removes what a kill left beside a checkpoint (partial `.tmp` files, replay files the checkpoint
        does not point to); returns their names."""
        orphans = sorted({os.path.basename(p) for p in glob.glob(self.file("*.tmp"))} |
                         {os.path.basename(p) for p in glob.glob(self.file("replay-*.npz"))} - {replay_file})
        for name in orphans:
            os.remove(self.file(name))
        return orphans

    def read_flags(self) -> dict:
        if not os.path.exists(self.file(FLAGS)):
            hint = " (a killed run's leftovers: start it again without --resume)" if self.leftovers() else ""
            raise ValueError(f"--resume: {self.path} holds no run (no {FLAGS}){hint}")
        saved = read_json(self.file(FLAGS), "flags.json")
        for key in ("settings", "config"):
            if not isinstance(saved.get(key), dict):
                raise ValueError(f"{self.file(FLAGS)}: has no {key!r} object; not a run's flags.json")
        if not self.has_checkpoint():
            raise ValueError(f"--resume: {self.path} has no {CHECKPOINT} (the run was killed before its first "
                             "checkpoint): start it again without --resume")
        return saved

    def record_resume(self, saved: dict, settings: dict) -> None:
        """Adds a resume to flags.json (after the checkpoint has been read back successfully); the first
        leg's steps and budget stay in `started`."""
        saved = dict(saved, started=saved.get("started", {k: saved["settings"][k] for k in ("steps", "wall_budget_s")}))
        saved = dict(saved, settings=dict(saved["settings"], **{k: settings[k] for k in ("steps", "device",
                                                                                      "wall_budget_s")}))
        saved.setdefault("resumes", []).append(dict(steps=settings["steps"], wall_budget_s=settings["wall_budget_s"],
                                                    mjland_commit=source_commit()))
        atomic_write_json(saved, self.file(FLAGS))

    def size_bytes(self) -> int:
        return sum(os.path.getsize(p) for p in glob.glob(self.file("**"), recursive=True) if os.path.isfile(p))


class Logger:
    """Scalars to metrics.csv and TensorBoard.

    Args:
      run: the `RunDirectory`.
      resumed_step: for a resumed run, the env step of the checkpoint it continues from: what a kill
        logged after that checkpoint is dropped, as the resumed run logs those steps again.
      revalidated_steps: the env steps of the validations the resumed run flies again (in flight at
        its checkpoint): their `eval/` rows are dropped too. TensorBoard, which can only drop events
        past a step, may show such a validation twice.
    """

    def __init__(self, run: RunDirectory, resumed_step: int = None, revalidated_steps=()):
        from torch.utils.tensorboard import SummaryWriter
        path = run.file(METRICS)
        new = not os.path.exists(path)
        if not new and resumed_step is not None:
            _drop_rows_after(path, resumed_step, set(revalidated_steps))
        self._file = open(path, "a", newline="")
        self._csv = csv.writer(self._file)
        if new:
            self._csv.writerow(["step", "updates", "wall_s", "name", "value"])
        self._tb = SummaryWriter(run.path, purge_step=None if resumed_step is None else resumed_step + 1)

    def log(self, step: int, updates: int, wall: float, scalars: dict) -> None:
        for name, value in scalars.items():
            if value is None:
                continue
            self._csv.writerow([step, updates, f"{wall:.2f}", name, f"{float(value):.6g}"])
            self._tb.add_scalar(name, float(value), step)
        self._file.flush()

    def close(self):
        self._file.close()
        self._tb.close()


def _drop_rows_after(path: str, step: int, revalidated_steps: set) -> None:
    """Rewrites metrics.csv without its rows after env step `step` and the validation rows at
    `revalidated_steps`, atomically."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    kept = rows[:1] + [row for row in rows[1:] if row and int(row[0]) <= step
                       and not (int(row[0]) in revalidated_steps and row[3].startswith("eval/"))]
    with atomic_write(path, "w") as f:
        csv.writer(f).writerows(kept)


def jsonable(obj) -> dict:
    """A dataclass as flags.json holds it (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(obj)))


def versions() -> dict:
    """Library versions, the code's commit, the machine and torch's thread count."""
    import torch
    names = ("mjland", "torch", "mujoco", "dm-control", "numpy")
    return dict({n: metadata.version(n) for n in names}, python=platform.python_version(),
                machine=f"{cpu_model()}, {os.cpu_count()} CPUs", cuda=torch.cuda.is_available(),
                mjland_commit=source_commit())


def source_commit(path: str = None):
    """The git commit of the code at `path` (default: this package's directory), with "+modified" when
    tracked code (Python, MJCF, TOML) differs from it; None outside a git checkout (an installed
    wheel) or without git."""
    path = path or os.path.dirname(os.path.abspath(__file__))

    def git(*args):
        return subprocess.run(["git", "-C", path, *args], capture_output=True, text=True, timeout=30)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return None
        # Pathspecs from the top of the checkout (":/"), not from `path`: the models and train.py too.
        modified = git("status", "--porcelain", "--untracked-files=no", "--",
                       *(f":/{spec}" for spec in CODE_FILES)).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("+modified" if modified else "")


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo on Linux)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()
