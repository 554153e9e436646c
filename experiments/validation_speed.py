"""What flying the validations in a process of their own buys: the same run three times, one after the other.

    python -m experiments.validation_speed --out runs/validation-speed [--task land_case2] [--seed 0] \\
        [--steps 15000] [--init_policy policies/land_case2.pt] [--from_step 5000]

The run of `--task`/`--seed` (the default `recipe` preset, `--steps` env steps, no resume files),
first with its validations in the learner's process (`validation_process` off, torch's default
threads), then with the default validator process (half the threads each), then with the validator and all
the threads in each process. Started from `--init_policy`, the validations fly whole landings as late
in a run, not the short crashes of a fresh actor. Printed, and written to `<out>/validation_speed.md`: each run's wall-clock from start to
end (the warm start included, the same in each) and its env steps per second of wall-clock
from its first training episode at or past `--from_step` to its last (validations included); and,
for a run with the first run's threads, whether it logged the same rows and ended with the same actor.
Run it on an otherwise idle machine: the runs are compared with each other.
"""

import csv
import dataclasses
import os
import time

from absl import app, flags

from mjland.agent.checkpoint import load_policy_file
from mjland.agent.config import preset
from mjland.bench import markdown_table
from mjland.files import atomic_write
from mjland.training import rundir, train
from mjland.training.progress import Progress
from mjland.training.settings import RunSettings

FLAGS = flags.FLAGS


def define_flags() -> None:
    flags.DEFINE_string("out", None, "Directory of the runs and the report.", required=True)
    flags.DEFINE_string("task", "land_case2", "The task.")
    flags.DEFINE_integer("seed", 0, "The runs' seed.")
    flags.DEFINE_integer("steps", 15_000, "Env steps of each run.", lower_bound=1)
    flags.DEFINE_string("init_policy", "policies/land_case2.pt", "The policy every run starts from ('' for none).")
    flags.DEFINE_integer("from_step", 5_000, "The measured rate starts at the first training episode past it.",
                         lower_bound=0)


def training_rate(logdir: str, from_step: int) -> float:
    """Env steps per second of wall-clock between the run's first training episode at or past
    `from_step` and its last, from its metrics.csv."""
    with open(os.path.join(logdir, rundir.METRICS), newline="") as f:
        ends = [(int(row["step"]), float(row["wall_s"])) for row in csv.DictReader(f)
                if row["name"] == "train/episode_steps" and int(row["step"]) >= from_step]
    if len(ends) < 2:
        raise ValueError(f"{logdir}: fewer than two training episodes past env step {from_step}")
    (first_step, first_wall), (last_step, last_wall) = ends[0], ends[-1]
    return (last_step - first_step) / (last_wall - first_wall)


# (run directory, validations in a process of their own, torch threads of each process: 0 the default)
VARIANTS = (("in_process", False, 0), ("validator", True, 0), ("validator_all_threads", True, "all"))


def logged(logdir: str) -> list:
    """metrics.csv's rows without the wall-clock and the rates, sorted (a validator's rows come later)."""
    with open(os.path.join(logdir, rundir.METRICS), newline="") as f:
        return sorted((row["step"], row["updates"], row["name"], row["value"]) for row in csv.DictReader(f)
                      if not row["name"].endswith("_per_s"))


def same_run(logdir: str, other: str) -> bool:
    """Whether two runs logged the same rows and ended with the same actor, to the bit."""
    import torch
    actors = [load_policy_file(os.path.join(path, rundir.LAST))["actor"] for path in (logdir, other)]
    return logged(logdir) == logged(other) and all(torch.equal(actors[0][k], actors[1][k]) for k in actors[0])


def measure(out: str, settings: RunSettings) -> list:
    """Trains the run in each of `VARIANTS`, one after the other; one row per run."""
    import torch
    rows, machines = [], torch.get_num_threads()   # before a run sets it
    for name, apart, threads in VARIANTS:
        logdir = os.path.join(out, name)
        threads = machines if threads == "all" else threads
        started = time.perf_counter()
        run = train(dataclasses.replace(settings, validation_process=apart, threads=threads), preset(settings.agent),
                    logdir, progress=Progress(settings.steps))
        rows.append(dict(validations="validator process" if apart else "learner's process", logdir=logdir,
                         threads=run.settings.threads, wall_s=time.perf_counter() - started,
                         rate=training_rate(logdir, FLAGS.from_step), rows=len(logged(logdir))))
    for row in rows[1:]:   # the same threads train the same run, wherever the validations fly
        if row["threads"] == rows[0]["threads"]:
            row["same"] = same_run(row["logdir"], rows[0]["logdir"])
    return rows


def report(rows: list, settings: RunSettings) -> str:
    base = rows[0]
    same = {None: "-", True: "yes", False: "no"}
    table = markdown_table(["validations fly in", "torch threads per process", "wall-clock (s)",
                            "env steps/s past --from_step", "rate / learner's process",
                            "metrics rows and last actor = the first run's"],
                           [[r["validations"], r["threads"], f"{r['wall_s']:.0f}", f"{r['rate']:.1f}",
                             f"{r['rate'] / base['rate']:.2f}", f"{same[r.get('same')]} ({r['rows']} rows)"]
                            for r in rows])
    return (f"`{settings.task}` seed {settings.seed}, {settings.steps} env steps from "
            f"`{settings.init_policy or 'scratch'}`, rate from env step {FLAGS.from_step}:\n\n{table}\n")


def main(argv):
    del argv
    settings = RunSettings(task=FLAGS.task, seed=FLAGS.seed, steps=FLAGS.steps, init_policy=FLAGS.init_policy or None,
                           resume_files=False)
    os.makedirs(FLAGS.out, exist_ok=True)
    text = report(measure(FLAGS.out, settings), settings)
    print(text)
    with atomic_write(os.path.join(FLAGS.out, "validation_speed.md"), "w") as f:
        f.write(text)


if __name__ == "__main__":
    define_flags()
    app.run(main)
