"""Sweeps: a grid of training runs as Ray Tune trials, each an ordinary run directory.

    python -m experiments.sweep --out runs/sweep-lr --tasks land_case1,land_case2 --seeds 0,1,2 \\
        --agents recipe,paper --set lr_actor=3e-5,1e-4 --set bc_weight=4,40 --steps 80000
    python -m experiments.sweep --out runs/sweep-lr --grid grid.json     # the grid from a JSON file
    python -m experiments.sweep --out runs/sweep-lr --report_only        # rebuild the tables and curves
    python -m experiments.sweep --address HEAD:6379 ...                  # on a running Ray cluster

The grid is every combination of the tasks, agent presets, seeds and `--set` values (agent options,
or run settings such as `steps` or `perturb`). Each trial runs `mjland.training.train` in
`<out>/<trial name>/`, the files `train.py` writes, and reports each validation to Tune as it comes.
A trial's name is `<task>-<agent>-seed<seed>` followed by `-<option>=<value>` per `--set`; its group,
the rows aggregated over seeds, is its name without the seed.

**Resume: the run directories are the source of truth.** The same command run again skips every
finished trial (its `policy_last.pt` reached the trial's steps or wall-clock budget), resumes every
other trial whose directory holds a checkpoint, and starts the rest afresh. Tune's own restore
(`Tuner.restore`) is not used: a trial's state is its checkpoint and replay (hundreds of MB) that
`train` already writes atomically, which Tune would copy again at every report; a driver killed
outright may leave Tune's experiment state behind its trials; and a grid grown by a seed or a value
must run as the same command, which `Tuner.restore` does not allow.

At the end, and with `--report_only`, `<out>/sweep.md`, `sweep.json` and `sweep_curves.png` are
written from every run directory in `<out>` (docs/sweeps.md).
"""

import csv
import dataclasses
import datetime
import glob
import itertools
import math
import os
import re
import sys
import warnings

import numpy as np
from absl import flags

import mjland
from mjland import cli
from mjland.agent.checkpoint import load_policy_file
from mjland.agent.config import PRESETS, Config, preset
from mjland.files import atomic_write, atomic_write_json, read_json
from mjland.training import RunSettings, rundir, train
from mjland.training.progress import Progress
from mjland.training.trainer import check_config, check_resume
from experiments.results import read_curve

TUNE_DIR = "tune"   # Tune's own records, one experiment per invocation, inside --out
REPORT_MD, REPORT_JSON, REPORT_PNG = "sweep.md", "sweep.json", "sweep_curves.png"
Z95 = 1.959964   # the standard normal quantile of a two-sided 95% interval
CONFIG_KINDS = {field.name: type(field.default) for field in dataclasses.fields(Config)}
# Run settings a trial may set (the others are the sweep's: task, agent, seed, threads, device, weather).
SETTING_KINDS = dict(steps=int, eval_every=int, eval_episodes=int, checkpoint_every=int, wall_budget_s=float,
                     perturb=bool, resume_files=bool, look=str)
GRID_KEYS = ("tasks", "agents", "seeds", "set") + tuple(SETTING_KINDS)


# -- trials --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Trial:
    """One training run of a sweep.

    Args:
      name: its run directory in the sweep's output directory; holds `-seed<seed>`.
      task, agent, seed: the run's task, agent preset and seed.
      options: agent options replacing the preset's.
      settings: `RunSettings` fields other than task, agent, seed, threads and device.
    """
    name: str
    task: str
    agent: str
    seed: int
    options: dict = dataclasses.field(default_factory=dict)
    settings: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not re.fullmatch(r"[A-Za-z0-9_.=+-]+", self.name) or f"-seed{self.seed}" not in self.name:
            raise ValueError(f"trial name {self.name!r} must hold -seed{self.seed} and only letters, digits "
                             "and _ . = + -")

    def run_settings(self, threads: int, device: str) -> RunSettings:
        return RunSettings(task=self.task, agent=self.agent, seed=self.seed, threads=threads, device=device,
                           **self.settings)

    def config(self) -> Config:
        config = preset(self.agent, **self.options)
        check_config(config)
        return config


def group_of(name: str) -> str:
    """The trial's name without its seed: the runs its seeds repeat."""
    return re.sub(r"-seed\d+(?=-|$)", "", name, count=1)


def value_text(value) -> str:
    """An option's value as trial names and `--set` spell it (tuples as 16x16)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def parse_value(name: str, value):
    """One value of option `name`, from command-line text or a JSON value, as the option's type; tuples
    are written 16x16 (or a JSON list)."""
    kind = CONFIG_KINDS.get(name) or SETTING_KINDS.get(name)
    if kind is None:
        raise ValueError(f"--set {name}: not an agent option or a run setting; valid: "
                         f"{', '.join(sorted(CONFIG_KINDS) + sorted(SETTING_KINDS))}")
    text = value.strip().lower() if isinstance(value, str) else None
    if kind is tuple:
        items = text.split("x") if text is not None else value if isinstance(value, list) else None
        parsed = tuple(_integer(item) for item in items) if items else None
        good = parsed is not None and None not in parsed
    elif kind is bool:
        parsed = value if isinstance(value, bool) else {"true": True, "false": False}.get(text)
        good = parsed is not None
    elif kind is int:
        parsed = _integer(value)
        good = parsed is not None
    elif kind is float:
        parsed = _number(value)
        good = parsed is not None
    else:
        parsed, good = value, isinstance(value, str)
    if not good:
        spelling = {tuple: "integers written 16x16", bool: "true or false", int: "an integer",
                    float: "a number"}.get(kind, "a string")
        raise ValueError(f"--set {name}: {value!r} is not {spelling}")
    return parsed


def _integer(value):
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and re.fullmatch(r"[+-]?\d+", value.strip()):
        return int(value)
    return None


def _number(value):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    try:
        return float(value) if isinstance(value, str) else None
    except ValueError:
        return None


def grid(tasks: list, agents: list, seeds: list, sweep: dict, settings: dict) -> list:
    """Every combination of tasks, agents, `sweep` values and seeds, seed by seed (all of seed 0 first,
    so an interrupted sweep has every combination once before any twice).

    Args:
      tasks, agents, seeds: lists of task names, preset names and integers.
      sweep: option name -> list of values (agent options and `SETTING_KINDS`), named in this order.
      settings: the run settings every trial shares (`RunSettings` fields).
    """
    for name, values in sweep.items():
        if not values:
            raise ValueError(f"--set {name}: no values")
    trials = []
    for seed, task, agent, values in itertools.product(seeds, tasks, agents, itertools.product(*sweep.values())):
        chosen = dict(zip(sweep, values))
        name = f"{task}-{agent}-seed{seed}" + "".join(f"-{k}={value_text(v)}" for k, v in chosen.items())
        trials.append(Trial(name, task, agent, seed,
                            options={k: v for k, v in chosen.items() if k in CONFIG_KINDS},
                            settings=dict(settings, **{k: v for k, v in chosen.items() if k in SETTING_KINDS})))
    return trials


# -- running ---------------------------------------------------------------------------------------
def plan(trials: list, out: str, cpus_per_trial: float, gpus_per_trial: float) -> dict:
    """{trial name: (RunSettings, Config)}: every trial checked before anything runs, each existing run
    directory against its trial's settings. Torch threads are the trial's whole CPUs (at least one);
    a trial with a GPU share trains on CUDA, the others on the CPU."""
    if not trials:
        raise ValueError("the sweep has no trials")
    names = [trial.name for trial in trials]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"trials named twice (the same values spelt twice?): {', '.join(repeated)}")
    if not (isinstance(cpus_per_trial, (int, float)) and cpus_per_trial > 0):
        raise ValueError(f"--cpus_per_trial must be > 0, got {cpus_per_trial!r}")
    if not (isinstance(gpus_per_trial, (int, float)) and gpus_per_trial >= 0):
        raise ValueError(f"--gpus_per_trial must be >= 0, got {gpus_per_trial!r}")
    threads, device = max(1, int(cpus_per_trial)), "cuda" if gpus_per_trial > 0 else "cpu"
    planned = {}
    for trial in trials:
        try:
            settings, config = trial.run_settings(threads, device), trial.config()
            check_recorded(os.path.join(out, trial.name), settings, config)
        except (TypeError, ValueError) as error:
            raise ValueError(f"trial {trial.name}: {error}") from None
        planned[trial.name] = (settings, config)
    return planned


def check_recorded(path: str, settings: RunSettings, config: Config) -> None:
    """ValueError when `path` holds a run (a checkpoint or a final policy) of other settings than the
    trial's, apart from those a resume may change."""
    run = rundir.RunDirectory(path)
    if os.path.exists(run.file(rundir.FLAGS)) and (run.has_checkpoint() or os.path.exists(run.file(rundir.LAST))):
        check_resume(read_json(run.file(rundir.FLAGS), "flags.json"), settings, config, run.file(rundir.FLAGS))


def finished(path: str, steps: int, wall_budget_s) -> bool:
    """Whether the run in `path` ended (`policy_last.pt` is written last) at `steps` env steps or
    after its wall-clock budget."""
    last = os.path.join(path, rundir.LAST)
    if not os.path.exists(last):
        return False
    if load_policy_file(last)["step"] >= steps:
        return True
    return wall_budget_s is not None and progress_of(path)[1] >= wall_budget_s


def progress_of(path: str) -> tuple:
    """(env steps, wall-clock s) of the last row of the run's metrics.csv; (0, 0.0) without one."""
    step, wall = 0, 0.0
    if os.path.exists(os.path.join(path, rundir.METRICS)):
        with open(os.path.join(path, rundir.METRICS), newline="") as f:
            for row in csv.DictReader(f):
                step, wall = max(step, int(row["step"])), max(wall, float(row["wall_s"]))
    return step, wall


class TuneProgress(Progress):
    """The run's progress lines, and each validation reported to Tune (`tune.report`)."""

    def validation(self, step: int, wall: float, scalars: dict, best: bool) -> None:
        from ray import tune
        super().validation(step, wall, scalars, best)
        tune.report(dict({k: v for k, v in scalars.items() if v is not None}, env_steps=step, wall_s=wall,
                         best=best))


def train_trial(config: dict, plan: dict, out: str) -> None:
    """Tune's trainable: the trial `config["trial"]` of `plan`, in `<out>/<name>`: resumed from its
    checkpoint when it holds one, else from the start."""
    name = config["trial"]
    settings, agent_config = plan[name]
    path = os.path.join(out, name)
    train(settings, agent_config, path, resume=rundir.RunDirectory(path).has_checkpoint(),
          progress=TuneProgress(settings.steps))


def tune_trial_name(trial) -> str:
    return trial.config["trial"]


def run_sweep(trials: list, out: str, cpus_per_trial: float = 1.0, gpus_per_trial: float = 0.0,
              max_concurrent: int = None, address: str = None) -> dict:
    """Trains `trials` as Ray Tune trials, then writes the report; returns {trial name: error} of the
    trials that failed (the others finished).

    Args:
      trials: the `Trial`s.
      out: the sweep's directory: a run directory per trial, Tune's records in `out/tune`, the report.
        On a cluster, a path every node sees (a shared filesystem).
      cpus_per_trial, gpus_per_trial: Ray resources of a trial (fractions allowed).
      max_concurrent: at most this many trials at a time (default: as many as the resources allow).
      address: a running Ray cluster (default: `RAY_ADDRESS`, else a local Ray started here). Ignored
        when Ray is already initialised in this process.
    """
    import ray
    from ray import tune
    out = os.path.abspath(out)
    planned = plan(trials, out, cpus_per_trial, gpus_per_trial)
    pending = {name: (settings, config) for name, (settings, config) in planned.items()
               if not finished(os.path.join(out, name), settings.steps, settings.wall_budget_s)}
    if len(pending) < len(planned):
        print(f"{len(planned) - len(pending)} of {len(planned)} trials finished before: not run again", flush=True)
    os.makedirs(out, exist_ok=True)
    if not pending:
        write_report(out)
        return {}
    if not ray.is_initialized():
        cluster = address or os.environ.get("RAY_ADDRESS")
        # On a cluster the experiments package travels with the job (mjland is installed on each node).
        ray.init(address=cluster, runtime_env=dict(py_modules=[os.path.dirname(__file__)]) if cluster else None)
    check_resources(ray.cluster_resources(), cpus_per_trial, gpus_per_trial)
    trainable = tune.with_resources(tune.with_parameters(train_trial, plan=pending, out=out),
                                    {"cpu": cpus_per_trial, "gpu": gpus_per_trial})
    tuner = tune.Tuner(trainable, param_space={"trial": tune.grid_search(list(pending))},
                       tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent,
                                                   trial_name_creator=tune_trial_name,
                                                   trial_dirname_creator=tune_trial_name),
                       run_config=tune.RunConfig(name=datetime.datetime.now().strftime("sweep-%Y%m%d-%H%M%S-%f"),
                                                 storage_path=os.path.join(out, TUNE_DIR)))
    results = tuner.fit()
    failed = {result.config["trial"]: result.error for result in results if result.error}
    if run_directories(out):
        write_report(out)
    else:
        print(f"{out}: no trial wrote its run directory here, so there is no report (on a cluster --out must "
              "be a filesystem every node shares)", flush=True)
    return failed


def check_resources(available: dict, cpus_per_trial: float, gpus_per_trial: float) -> None:
    """ValueError when the cluster's resources in all cannot hold one trial (Tune would wait for ever)."""
    for name, wanted in (("CPU", cpus_per_trial), ("GPU", gpus_per_trial)):
        if wanted > available.get(name, 0):
            raise ValueError(f"--{name.lower()}s_per_trial {wanted:g}: the Ray cluster has "
                             f"{available.get(name, 0):g} {name}s in all")


# -- the report ------------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple:
    """The Wilson score interval of a binomial proportion (95% by default)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"Wilson interval needs 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def run_directories(out: str) -> list:
    """The run directories in `out` (those holding a flags.json), by name."""
    return sorted(os.path.dirname(path) for path in glob.glob(os.path.join(out, "*", rundir.FLAGS)))


def read_validations(path: str) -> list:
    """The run's validations (`experiments.results.read_curve`); none before its first."""
    try:
        return read_curve(path)
    except (FileNotFoundError, ValueError):
        return []


def trial_summary(path: str) -> dict:
    """One run directory's row: how far it got, its last validation, its first landing and the
    validation of its chosen policy (policy.pt)."""
    settings = read_json(os.path.join(path, rundir.FLAGS), "flags.json")["settings"]
    curve = read_validations(path)
    steps, wall = progress_of(path)
    episodes = settings["eval_episodes"]
    row = dict(name=os.path.basename(path), group=group_of(os.path.basename(path)), task=settings["task"],
               agent=settings["agent"], seed=settings["seed"], episodes=episodes,
               status="finished" if finished(path, settings["steps"], settings.get("wall_budget_s")) else "unfinished",
               env_steps=steps, wall_s=wall, validations=len(curve),
               final=None, first_landing=None, chosen=None)
    if curve:
        last = curve[-1]
        landings = round(last["success_rate"] * episodes)
        row["final"] = dict(step=last["step"], wall_s=last["wall_s"], landed_rate=last["success_rate"],
                            landings=landings, landed_ci=wilson_interval(landings, episodes),
                            lateral_error=last.get("lateral_error"))
        landing = next((r for r in curve if r["success_rate"] > 0), None)
        if landing:
            row["first_landing"] = dict(step=landing["step"], wall_s=landing["wall_s"])
    if os.path.exists(os.path.join(path, rundir.RESULT)):
        step = load_policy_file(os.path.join(path, rundir.RESULT))["step"]
        chosen = next((r for r in curve if r["step"] == step), None)
        if chosen:
            row["chosen"] = dict(step=step, wall_s=chosen["wall_s"], landed_rate=chosen["success_rate"])
    return row


def spread(values: list) -> dict:
    """Median, min and max of the values that are known; None when none is."""
    known = [v for v in values if v is not None]
    if not known:
        return None
    return dict(median=float(np.median(known)), min=float(min(known)), max=float(max(known)), n=len(known))


def group_summaries(rows: list) -> list:
    """The trial rows aggregated over seeds, per group (task x preset x options), in first-seen order."""
    groups = {}
    for row in rows:
        groups.setdefault(row["group"], []).append(row)
    summaries = []
    for group, members in groups.items():
        finals = [r["final"] for r in members if r["final"]]
        pooled = None
        if len(finals) == len(members):
            landings, episodes = sum(f["landings"] for f in finals), sum(r["episodes"] for r in members)
            pooled = dict(landings=landings, episodes=episodes, ci=wilson_interval(landings, episodes))
        summaries.append(dict(
            group=group, task=members[0]["task"], agent=members[0]["agent"],
            seeds=[r["seed"] for r in members], finished=sum(r["status"] == "finished" for r in members),
            final_landed_rate=spread([f["landed_rate"] for f in finals]), pooled_landed=pooled,
            final_lateral_error=spread([f["lateral_error"] for f in finals]),
            landed_seeds=sum(r["first_landing"] is not None for r in members),
            first_landing_steps=spread([r["first_landing"]["step"] for r in members if r["first_landing"]]),
            first_landing_wall_s=spread([r["first_landing"]["wall_s"] for r in members if r["first_landing"]]),
            chosen_steps=spread([r["chosen"]["step"] for r in members if r["chosen"]]),
            chosen_wall_s=spread([r["chosen"]["wall_s"] for r in members if r["chosen"]])))
    return summaries


def curve_spread(curves: list, x: str, y: str) -> tuple:
    """Median, min and max over runs of `y` against `x` (each run holding its last validation's value
    until its next): at the runs' validations from where every run has one to where the first run
    ends. Returns arrays (xs, median, low, high); unknown values (no touchdown) are NaN."""
    start, end = max(c[0][x] for c in curves), min(c[-1][x] for c in curves)
    xs = np.array(sorted({r[x] for c in curves for r in c if start <= r[x] <= end}), dtype=float)
    held = np.full((len(curves), len(xs)), np.nan)
    for i, curve in enumerate(curves):
        at = np.array([r[x] for r in curve], dtype=float)
        value = np.array([np.nan if r.get(y) is None else r[y] for r in curve], dtype=float)
        held[i] = value[np.searchsorted(at, xs, side="right") - 1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # a column with no value stays NaN
        return xs, np.nanmedian(held, axis=0), np.nanmin(held, axis=0), np.nanmax(held, axis=0)


def plot_curves(curves_by_group: dict, path: str) -> None:
    """Landed rate and lateral error against env steps and wall-clock: per group, the median over its
    seeds and their min-max band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    legend_inches = 0.4 + 0.18 * len(curves_by_group)   # the legend goes under the plots: names are long
    figure, axes = plt.subplots(2, 2, figsize=(12, 8 + legend_inches), squeeze=False)
    panels = [("success_rate", "validation landed rate"), ("lateral_error", "lateral error at touchdown, m")]
    for row, (y, label) in enumerate(panels):
        for column, (x, x_label) in enumerate((("step", "env steps"), ("wall_s", "wall-clock, s"))):
            axis = axes[row][column]
            for colour, (group, curves) in enumerate(curves_by_group.items()):
                xs, median, low, high = curve_spread(curves, x, y)
                axis.plot(xs, median, color=f"C{colour % 10}", label=f"{group} ({len(curves)} seeds)")
                axis.fill_between(xs, low, high, color=f"C{colour % 10}", alpha=0.2, linewidth=0)
            axis.set_xlabel(x_label)
            axis.set_ylabel(label)
            axis.grid(alpha=0.3)
    figure.legend(*axes[0][0].get_legend_handles_labels(), loc="lower left", fontsize=7, frameon=False)
    figure.suptitle("median over seeds (line) and their min-max (band)")
    figure.tight_layout(rect=(0, legend_inches / (8 + legend_inches), 1, 1))
    with atomic_write(path) as f:
        figure.savefig(f, format="png", dpi=100)
    plt.close(figure)


def write_report(out: str) -> dict:
    """Writes sweep.md, sweep.json and sweep_curves.png in `out` from its run directories; returns the
    report ({"trials": rows, "groups": aggregates})."""
    paths = run_directories(out)
    if not paths:
        raise ValueError(f"{out}: holds no run directories (no */{rundir.FLAGS}); on a cluster --out must be a "
                         "filesystem every node shares")
    rows = [trial_summary(path) for path in paths]
    report = dict(trials=rows, groups=group_summaries(rows))
    atomic_write_json(report, os.path.join(out, REPORT_JSON))
    with atomic_write(os.path.join(out, REPORT_MD), "w") as f:
        f.write(markdown(report, out))
    curves = {}
    for path, row in zip(paths, rows):
        if row["validations"]:
            curves.setdefault(row["group"], []).append(read_validations(path))
    if curves:
        plot_curves(curves, os.path.join(out, REPORT_PNG))
    return report


def markdown(report: dict, out: str) -> str:
    """The report's two tables: one row per trial, one per group of seeds."""
    def cell(value, style):
        return "-" if value is None else style.format(value)

    def stats(s, style):
        return "-" if s is None else f"{style.format(s['median'])} [{style.format(s['min'])}, {style.format(s['max'])}]"

    def ci(interval):
        return f"{interval[0]:.0%}-{interval[1]:.0%}"

    lines = [f"# Sweep {out}", "", "Rebuild with `python -m experiments.sweep --report_only --out DIR`. Landed "
             "rates are of the noise-free validation episodes (`eval_episodes` per validation); the 95% "
             "interval is Wilson's. The chosen policy is the run's policy.pt (mjland.training.trainer).", "",
             "## Trials", "",
             "| trial | status | env steps | wall s | validations | final landed | 95% CI | final lateral error m | "
             "first landing env steps | first landing wall s | chosen env steps | chosen wall s | chosen landed |",
             "|" + "---|" * 13]
    for r in report["trials"]:
        final, first, chosen = r["final"] or {}, r["first_landing"] or {}, r["chosen"] or {}
        cells = [r["name"], r["status"], str(r["env_steps"]), f"{r['wall_s']:.0f}", str(r["validations"]),
                 "-" if not final else f"{final['landings']}/{r['episodes']}",
                 "-" if not final else ci(final["landed_ci"]), cell(final.get("lateral_error"), "{:.2f}"),
                 cell(first.get("step"), "{}"), cell(first.get("wall_s"), "{:.0f}"), cell(chosen.get("step"), "{}"),
                 cell(chosen.get("wall_s"), "{:.0f}"), cell(chosen.get("landed_rate"), "{:.0%}")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Over seeds (median [min, max])", "",
              "| group | seeds | finished | final landed rate | pooled 95% CI | final lateral error m | seeds that "
              "landed | first landing env steps | first landing wall s | chosen env steps | chosen wall s |",
              "|" + "---|" * 11]
    for g in report["groups"]:
        pooled = g["pooled_landed"]
        cells = [g["group"], ",".join(str(s) for s in g["seeds"]), f"{g['finished']}/{len(g['seeds'])}",
                 stats(g["final_landed_rate"], "{:.0%}"),
                 "-" if pooled is None else f"{pooled['landings']}/{pooled['episodes']}: {ci(pooled['ci'])}",
                 stats(g["final_lateral_error"], "{:.2f}"), f"{g['landed_seeds']}/{len(g['seeds'])}",
                 stats(g["first_landing_steps"], "{:.0f}"), stats(g["first_landing_wall_s"], "{:.0f}"),
                 stats(g["chosen_steps"], "{:.0f}"), stats(g["chosen_wall_s"], "{:.0f}")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# -- the command -----------------------------------------------------------------------------------
def define_flags(flag_values=flags.FLAGS) -> None:
    define = dict(flag_values=flag_values)
    defaults = RunSettings()
    flags.DEFINE_string("out", None, "The sweep's directory: a run directory per trial, Tune's records in "
                        f"{TUNE_DIR}/, the report. On a cluster, a path every node shares.", **define)
    flags.DEFINE_string("grid", None, "A JSON file holding the grid: any of " + ", ".join(GRID_KEYS) + " (set: "
                        "{option: [values]}); flags given on the command line replace its keys.", **define)
    flags.DEFINE_list("tasks", [defaults.task], f"Tasks: {', '.join(mjland.TASKS)}.", **define)
    flags.DEFINE_list("agents", [defaults.agent], f"Agent presets: {', '.join(PRESETS)}.", **define)
    flags.DEFINE_list("seeds", [str(defaults.seed)], "Seeds (integers).", **define)
    flags.DEFINE_multi_string("set", [], "option=v1,v2: an agent option (or a run setting: "
                              f"{', '.join(SETTING_KINDS)}) and its values; tuples as 16x16. Repeatable.", **define)
    flags.DEFINE_integer("steps", None, "Env steps per trial (default: the task's, mjland.training.settings."
                         "DEFAULT_STEPS).", lower_bound=1, **define)
    flags.DEFINE_integer("eval_every", defaults.eval_every, "Env steps between validations.", lower_bound=1, **define)
    flags.DEFINE_integer("eval_episodes", defaults.eval_episodes, "Episodes per validation.", lower_bound=1,
                         **define)
    flags.DEFINE_integer("checkpoint_every", defaults.checkpoint_every, "Env steps between checkpoints.",
                         lower_bound=1, **define)
    flags.DEFINE_float("wall_budget_s", None, "Also end each trial after this many seconds of wall-clock.",
                       lower_bound=1e-3, **define)
    flags.DEFINE_bool("perturb", defaults.perturb, "Train on starts drawn around the task's own.", **define)
    flags.DEFINE_bool("resume_files", defaults.resume_files, "Keep what a resume needs (checkpoint, replay).",
                      **define)
    flags.DEFINE_string("look", None, "What the camera sees in every trial: random or a parameterised look "
                        "(train.py --look).", **define)
    cli.define_weather_flags(fraction=True, flag_values=flag_values)
    flags.DEFINE_float("cpus_per_trial", 1.0, "Ray CPUs per trial; its torch threads are the whole CPUs.",
                       **define)
    flags.DEFINE_float("gpus_per_trial", 0.0, "Ray GPUs per trial (a fraction shares a GPU); > 0 trains on "
                       "CUDA.", lower_bound=0.0, **define)
    flags.DEFINE_integer("max_concurrent", None, "At most this many trials at a time.", lower_bound=1, **define)
    flags.DEFINE_string("address", None, "A running Ray cluster (default: RAY_ADDRESS, else a local Ray).",
                        **define)
    flags.DEFINE_bool("report_only", False, "Only rebuild the report from the run directories in --out.", **define)


def read_grid(path: str) -> dict:
    """The grid file: a JSON object of `GRID_KEYS`, or ValueError naming what is wrong."""
    grid_file = read_json(path, "grid")
    unknown = sorted(set(grid_file) - set(GRID_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown}; valid: {', '.join(GRID_KEYS)}")
    for key in ("tasks", "agents", "seeds"):
        if key in grid_file and not (isinstance(grid_file[key], list) and grid_file[key]):
            raise ValueError(f"{path}: {key} must be a non-empty list")
    sweep = grid_file.get("set", {})
    if not isinstance(sweep, dict) or not all(isinstance(v, list) for v in sweep.values()):
        raise ValueError(f"{path}: set must be an object of option: [values]")
    return grid_file


def trials_from_flags(values=flags.FLAGS) -> list:
    """The trials of the command line and its --grid file (the command line's flags win)."""
    grid_file = read_grid(values.grid) if values.grid else {}

    def given(key):
        return values[key].value if values[key].present or key not in grid_file else grid_file[key]
    seeds = [_integer(seed) for seed in given("seeds")]
    if None in seeds:
        raise ValueError(f"--seeds: expected integers, got {given('seeds')}")
    sweep = {name: [parse_value(name, v) for v in options] for name, options in grid_file.get("set", {}).items()}
    for entry in values.set:
        name, equals, options = entry.partition("=")
        if not equals:
            raise ValueError(f"--set {entry!r}: expected option=value1,value2")
        sweep[name.strip()] = [parse_value(name.strip(), v) for v in options.split(",")]
    settings = {key: given(key) for key in SETTING_KINDS}
    for key, value in settings.items():
        if value is not None:
            settings[key] = parse_value(key, value)
    settings["weather"] = cli.weather_from_flags(values)
    return grid(given("tasks"), given("agents"), seeds, sweep, settings)


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    values = flags.FLAGS
    if not values.out:
        raise ValueError("--out: the sweep's directory is required")
    report = f"report: {os.path.join(values.out, REPORT_MD)}, {REPORT_JSON}, {REPORT_PNG}"
    if values.report_only:
        write_report(values.out)
        print(report)
        return 0
    trials = trials_from_flags(values)
    failed = run_sweep(trials, values.out, values.cpus_per_trial, values.gpus_per_trial, values.max_concurrent,
                       values.address)
    print(report)
    for name, error in failed.items():
        sys.stderr.write(f"trial {name} failed: {error}\n")
    if failed:
        sys.stderr.write(f"{len(failed)} of {len(trials)} trials failed; the same command resumes them\n")
    return 1 if failed else 0


if __name__ == "__main__":
    define_flags()
    cli.run(main)
