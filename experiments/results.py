"""The report's results, generated: ship a run's policy, evaluate, plot, animate.

    python -m experiments.results ship --run runs/land_case1-recipe-seed0 --name land_case1
    python -m experiments.results curve --run runs/land_case1-paper-seed0
    python -m experiments.results evaluate [--tasks land_case1,land_case2] [--episodes 100]
    python -m experiments.results render
    python -m experiments.results gif

`ship` copies a run's result (its `policy.pt`, which the run chose by its validation rule) into
policies/ with its flags, its evaluation curve (docs/curves/) and a summary (policies/<name>.md).
`curve` keeps only the curve (a run that is not shipped, e.g. the `paper` preset). `evaluate` flies
every shipped policy and the autopilot on the same seeded starts (REPORT_SEED, held out from training
and validation), under each CONDITION, into docs/results.json (tasks not named keep their earlier
results if they were flown on the same seed). `render` writes docs/learning_curves.png and the
generated section of docs/results.md from those files. `gif` makes docs/landings.gif: one landing per
task by its shipped policy.
"""

import csv
import dataclasses
import json
import os
import shutil
import typing

import numpy as np
from absl import flags

from mjland import cli
from mjland import evaluate as evaluation
from mjland.agent.config import from_saved, preset
from mjland.files import atomic_write, atomic_write_json, read_json
from mjland.training.settings import RunSettings, settings_from_record
from mjland.weather import Weather

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POLICIES = os.path.join(ROOT, "policies")
DOCS = os.path.join(ROOT, "docs")
CURVES = os.path.join(DOCS, "curves")
RESULTS_JSON = os.path.join(DOCS, "results.json")
RESULTS_PAGE = os.path.join(DOCS, "results.md")
BEGIN, END = "<!-- results:begin (python -m experiments.results render) -->", "<!-- results:end -->"

TASKS = ("land_case1", "land_case2", "land_case3", "land_random")
# Training draws its starts from the run's seed and validates on mjland.training.validation.VALIDATION_SEED,
# so the report's starts come from a seed no run trains or chooses with: they are held out.
REPORT_SEED = 100     # the starts of docs/results.json (evaluate)
# The paper's section 5.3-5.4, one run per case on its fixed start: final height, lateral error (m).
PAPER = dict(land_case1=(0.17, 0.04), land_case2=(0.18, 0.5), land_case3=(0.17, 0.3))
# name: (episodes or None for `--episodes`, perturbed starts, turbulence level). land_random draws its
# own starts, so it flies only the seeded conditions and is never perturbed.
CONDITIONS = {
    "fixed start": (1, False, None),
    "perturbed starts": (None, True, None),
    "perturbed, light turbulence": (None, True, "light"),
    "perturbed, moderate turbulence": (None, True, "moderate"),
}
CURVE_KEYS = ("return", "success_rate", "paper_criterion_rate", "final_height", "lateral_error",
              "heading_error_deg", "sink_rate")


def policy_path(task: str) -> str:
    return os.path.join(POLICIES, f"{task}.pt")


# -- curves and shipping ----------------------------------------------------------------------
def read_curve(run: str) -> list:
    """The run's noise-free evaluations from its metrics.csv: one dict per evaluation, by env step."""
    rows = {}
    with open(os.path.join(run, "metrics.csv")) as f:
        for record in csv.DictReader(f):
            if record["name"].startswith("eval/"):
                row = rows.setdefault(int(record["step"]), dict(step=int(record["step"]),
                                                                 wall_s=float(record["wall_s"])))
                row[record["name"][5:]] = float(record["value"]) if record["value"] not in ("", "None") else None
    if not rows:
        raise ValueError(f"{run}/metrics.csv holds no evaluations (eval/* rows)")
    return [rows[step] for step in sorted(rows)]


def write_curve(run: str) -> str:
    """Copies the run's evaluation curve to docs/curves/<run name>.csv with its settings; returns the path."""
    settings = json.load(open(os.path.join(run, "flags.json")))["settings"]
    os.makedirs(CURVES, exist_ok=True)
    path = os.path.join(CURVES, f"{os.path.basename(os.path.normpath(run))}.csv")
    with atomic_write(path, "w") as f:
        f.write(f"# task={settings['task']} agent={settings['agent']} seed={settings['seed']}\n")
        writer = csv.DictWriter(f, ["step", "wall_s", *CURVE_KEYS], extrasaction="ignore")
        writer.writeheader()
        writer.writerows(read_curve(run))
    return path


def load_curve(path: str) -> tuple:
    """(label fields, rows) of a docs/curves file."""
    with open(path) as f:
        header = dict(item.split("=") for item in f.readline()[1:].split())
        rows = [{k: float(v) if v not in ("", "None") else None for k, v in row.items()} for row in csv.DictReader(f)]
    return header, rows


def train_commands(flags_json: dict, run_name: str) -> list:
    """The train.py command lines of the run in runs/<run_name>: the first, then one per `--resume`
    (flags.json records them)."""
    settings, defaults = flags_json["settings"], RunSettings()
    resumes = flags_json.get("resumes", [])
    parts = [f"python train.py --task {settings['task']} --agent {settings['agent']} --seed {settings['seed']}"]
    for key in ("eval_every", "eval_episodes", "checkpoint_every", "threads", "num_envs", "assumed_turbulence",
                "init_policy"):
        if settings[key] != getattr(defaults, key):
            parts.append(f"--{key} {settings[key]}")
    for key in ("perturb", "resume_files"):
        if settings[key] != getattr(defaults, key):
            parts.append(f"--{'' if settings[key] else 'no'}{key}")
    weather = settings_from_record(settings).weather
    if weather.wind != (0.0, 0.0, 0.0):
        parts.append(f"--wind {','.join(f'{v:g}' for v in weather.wind)}")
    if weather.turbulence is not None:
        parts.append(f"--turbulence {weather.turbulence}")
    if weather.axes != "uvw":
        parts.append(f"--turbulence_axes {weather.axes}")
    if weather.fraction != 1.0:
        parts.append(f"--turbulence_fraction {weather.fraction:g}")
    if weather.wind_draw:
        parts.append(f"--wind_draw {weather.wind_draw:g}")
    if weather.w20_draw is not None:
        parts.append(f"--w20_draw {weather.w20_draw[0]:g},{weather.w20_draw[1]:g}")
    config, preset_config = from_saved(flags_json["config"]), preset(settings["agent"])
    for field in dataclasses.fields(config):   # agent options that differ from the preset
        value = getattr(config, field.name)
        if value != getattr(preset_config, field.name):
            text = ",".join(map(str, value)) if isinstance(value, tuple) else str(value).lower() \
                if isinstance(value, bool) else str(value)
            parts.append(f"--{field.name} {text}")
    if run_name != f"{settings['task']}-{settings['agent']}-seed{settings['seed']}":
        parts.append(f"--logdir runs/{run_name}")
    base = " ".join(parts)

    def budget(seconds):
        return f" --wall_budget_s {seconds:g}" if seconds is not None else ""
    first = flags_json.get("started", settings)   # the first leg's, kept apart once the run was resumed
    return [f"{base} --steps {first['steps']}{budget(first['wall_budget_s'])}"] + [
        f"{base} --steps {r['steps']}{budget(r['wall_budget_s'])} --resume" for r in resumes]


def ship(run: str, name: str) -> list:
    """Copies the run's result (`policy.pt`, chosen by the run's validation rule) into policies/ with
    its flags, curve and a few-line summary; returns the files written."""
    source = os.path.join(run, "policy.pt")
    if not os.path.exists(source):
        raise ValueError(f"{source}: no such file (has the run made a validation?)")
    flags_json = read_json(os.path.join(run, "flags.json"), "flags.json")
    from mjland.agent.checkpoint import load_policy_file   # torch: not imported for a flag error
    policy = load_policy_file(source)
    curve = read_curve(run)
    target = policy_path(name)
    shutil.copyfile(source, target)
    shutil.copyfile(os.path.join(run, "flags.json"), os.path.join(POLICIES, f"{name}.flags.json"))
    curve_path = write_curve(run)
    settings, versions = flags_json["settings"], flags_json["versions"]
    validation = policy["evaluation"]
    commit = versions.get("mjland_commit") or "an unrecorded commit"
    lines = [f"# policies/{name}.pt", "",
             f"The `{settings['agent']}` preset on `{settings['task']}`, seed {settings['seed']}, code at {commit}, "
             f"on {versions.get('machine', 'an unrecorded machine')}: {curve[-1]['wall_s']:.0f} s of wall-clock for "
             f"{curve[-1]['step']} env steps.", "", "```sh",
             *train_commands(flags_json, os.path.basename(os.path.normpath(run))),
             f"python -m experiments.results ship --run {os.path.relpath(run, ROOT)} --name {name}", "```", "",
             f"The run's own choice (its `policy.pt`): the actor of the validation at env step {policy['step']}, "
             f"landed {validation['eval/success_rate']:.0%} of {settings['eval_episodes']} validation starts. "
             f"Curve: `docs/curves/{os.path.basename(curve_path)}`; its numbers on the report's starts: "
             "docs/results.md.", ""]
    summary = os.path.join(POLICIES, f"{name}.md")
    with atomic_write(summary, "w") as f:
        f.write("\n".join(lines))
    return [target, os.path.join(POLICIES, f"{name}.flags.json"), curve_path, summary]


# -- evaluation --------------------------------------------------------------------------------
FLOWN = ("policy", "autopilot")


def evaluate_all(tasks, episodes: int, seed: int = REPORT_SEED, progress=print, fly=FLOWN) -> dict:
    """Flies each task's shipped policy and the autopilot under every condition; merges the
    summaries into docs/results.json and returns its contents.

    Args:
      fly: which of FLOWN to fly; the cells of the other stay as docs/results.json holds them, which
        must be of the same seed and episode counts (for example the autopilot alone after a change
        to its law, the shipped policies' cells kept).
    """
    unknown = sorted(set(fly) - set(FLOWN))
    if unknown or not fly:
        raise ValueError(f"fly: {unknown or 'nothing'}; choose from {', '.join(FLOWN)}")
    for task in tasks:
        if not os.path.exists(policy_path(task)):
            raise ValueError(f"{policy_path(task)}: no shipped policy for {task}")
    recorded = json.load(open(RESULTS_JSON)) if os.path.exists(RESULTS_JSON) else {}
    cells = list(_report_cells(tasks, episodes))
    # Every kept cell is checked before anything flies: a refusal comes at once, not after hours.
    kept = {cell: _recorded_cell(recorded, seed, cell.task, cell.condition, cell.label, cell.episodes)
            for cell in cells if cell.label not in fly}
    results = {}
    for cell in cells:
        if cell.label in fly:
            summary = evaluation.evaluate_policy(cell.flown_task, cell.spec, cell.episodes, seed,
                                                 Weather(turbulence=cell.level), perturb=cell.perturb)["summary"]
            progress(f"{cell.task} | {cell.condition} | {cell.label}: landed {summary['success_rate']:.0%}")
        else:
            summary = kept[cell]
        results.setdefault(cell.task, {}).setdefault(cell.condition, {})[cell.label] = summary
    # Merge with the file as it is now (an evaluation of other tasks may have finished meanwhile). One
    # table holds one set of starts: tasks evaluated on another seed are dropped.
    merged = json.load(open(RESULTS_JSON)) if os.path.exists(RESULTS_JSON) else {}
    if merged.pop("episodes_seed", seed) != seed:
        progress(f"dropped the results of {', '.join(sorted(set(merged) - set(results))) or 'no other task'}: "
                 f"another seed")
        merged = {}
    merged.update(results)
    os.makedirs(DOCS, exist_ok=True)
    atomic_write_json(dict(sorted(merged.items()), episodes_seed=seed), RESULTS_JSON)
    return merged


class ReportCell(typing.NamedTuple):
    """One cell of the report: `label` ("policy" or "autopilot") flying `spec` on `episodes` starts of
    `flown_task`, filed under `task` and `condition`."""
    task: str
    condition: str
    label: str
    spec: str
    flown_task: str
    episodes: int
    perturb: bool
    level: typing.Optional[str]   # a turbulence level, or None for still air


def _report_cells(tasks, episodes: int):
    """The report's `ReportCell`s in order. The generalist is also flown on each paper case's own fixed
    start, by that case's rules."""
    for task in tasks:
        for condition, (count, perturb, level) in CONDITIONS.items():
            if task == "land_random" and count == 1:
                continue
            if task == "land_random":
                condition = condition.replace("perturbed", "random")
            for label, spec in (("policy", policy_path(task)), ("autopilot", "autopilot")):
                yield ReportCell(task, condition, label, spec, task, count or episodes,
                                 perturb and task != "land_random", level)
        if task == "land_random":
            for case in PAPER:
                for label, spec in (("policy", policy_path(task)), ("autopilot", "autopilot")):
                    yield ReportCell(task, f"{case} fixed start", label, spec, case, 1, False, None)


def _recorded_cell(recorded: dict, seed: int, task: str, condition: str, label: str, episodes: int) -> dict:
    """The summary docs/results.json holds for one cell, refused unless it is of `seed` and `episodes`."""
    cell = recorded.get(task, {}).get(condition, {}).get(label) if recorded.get("episodes_seed") == seed else None
    if cell is None or cell.get("episodes") != episodes:
        raise ValueError(f"{RESULTS_JSON} holds no {label} result for {task} | {condition} of {episodes} episodes "
                         f"on seed {seed} to keep: fly the {label} too")
    return cell


# -- rendering ---------------------------------------------------------------------------------
def _cell(summary: dict) -> list:
    def metric(key):
        s = summary[key]
        return "-" if s is None else f"{s['mean']:.3f} / {s['worst']:.2f}"
    return [f"{summary['success_rate']:.0%}", f"{summary['paper_criterion_rate']:.0%}",
            metric("final_height"), metric("lateral_error"), _misses(summary)]


def _misses(summary: dict) -> str:
    """Episodes that did not land, by limit exceeded at touchdown or by how they ended: "lateral 20, sink 3"."""
    if "missed" not in summary:   # evaluated before the outcome named its missed limits
        return "?"
    n = summary["episodes"]
    return ", ".join(f"{name} {round(share * n)}" for name, share in summary["missed"].items()) or "-"


def results_table(results: dict) -> str:
    header = ("| policy | starts | episodes | policy landed | policy paper crit. | policy final height m (mean / worst) "
              "| policy lateral m (mean / worst) | policy not landed: why | autopilot landed | autopilot paper crit. "
              "| autopilot final height m | autopilot lateral m | autopilot not landed: why "
              "| paper: final height / lateral m |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for task in TASKS:
        for condition, cells in results.get(task, {}).items():
            case = task if condition == "fixed start" else condition.split()[0]   # "land_caseN fixed start"
            paper = PAPER.get(case) if condition.endswith("fixed start") else None
            row = [f"{task}.pt", condition, str(cells["policy"]["episodes"]), *_cell(cells["policy"]),
                   *_cell(cells["autopilot"]), f"< {paper[0]} / < {paper[1]}" if paper else ""]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot_curves(path: str) -> list:
    """One row per task: success rate and return, each against env steps and wall-clock, for every
    docs/curves file (the `paper` preset dashed); each row's legend beside it."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    files = sorted(f for f in os.listdir(CURVES) if f.endswith(".csv"))
    curves = [(name[:-4], *load_curve(os.path.join(CURVES, name))) for name in files]   # label: the run directory
    tasks = [t for t in TASKS if any(header["task"] == t for _, header, _ in curves)]
    panels = [(x_key, y_key) for y_key in ("success_rate", "return") for x_key in ("step", "wall_s")]
    figure, axes = plt.subplots(len(tasks), len(panels), figsize=(20, 3.2 * len(tasks)), squeeze=False)
    for row_axes, task in zip(axes, tasks):
        runs = [curve for curve in curves if curve[1]["task"] == task]
        colours = plt.get_cmap("tab20")(np.linspace(0, 1, len(runs)))   # more runs than a default cycle
        for (label, header, rows), colour in zip(runs, colours):
            style = dict(linestyle="--" if header["agent"] == "paper" else "-", marker=".", color=colour, label=label)
            for ax, (x_key, y_key) in zip(row_axes, panels):
                ax.plot([r[x_key] for r in rows], [r[y_key] for r in rows], **style)
        for ax, (x_key, y_key) in zip(row_axes, panels):
            ax.set(xlabel="env steps" if x_key == "step" else "wall-clock s (2-core CPU)", title=task,
                   ylabel="landed (noise-free evaluation)" if y_key == "success_rate" else "evaluation return")
        row_axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    figure.tight_layout()
    figure.savefig(path, dpi=60)
    plt.close(figure)
    return files


def training_table() -> str:
    lines = ["| run | preset | env steps | wall-clock s | evaluations with a landing | best evaluation landed | "
             "last evaluation |", "|---|---|---|---|---|---|---|"]
    for name in sorted(f for f in os.listdir(CURVES) if f.endswith(".csv")):
        header, rows = load_curve(os.path.join(CURVES, name))
        last = rows[-1]
        final = (f"landed {last['success_rate']:.0%}" if last["success_rate"] else
                 f"not landed: final height {last['final_height']:.2f} m" + (
                     f", lateral {last['lateral_error']:.2f} m" if last["lateral_error"] is not None else ""))
        landed = sum(row["success_rate"] > 0 for row in rows)
        best = max(row["success_rate"] for row in rows)
        lines.append(f"| {name[:-4]} | {header['agent']} | {int(last['step'])} | {last['wall_s']:.0f} | "
                     f"{landed} of {len(rows)} | {best:.0%} | {final} |")
    return "\n".join(lines)


def _ablation_lines() -> list:
    path = os.path.join(DOCS, "ablation.md")
    if not os.path.exists(path):
        return []
    body = open(path).read().split("\n", 1)[1].strip()   # without its title
    return ["Agent options, one at a time (docs/ablation.md):", "", body, ""]


def render() -> str:
    """Writes docs/learning_curves.png and the generated section of docs/results.md; returns the section."""
    text = open(RESULTS_PAGE).read()
    if text.count(BEGIN) != 1 or text.count(END) != 1:
        raise ValueError(f"{RESULTS_PAGE}: needs exactly one pair of results markers ({BEGIN} ... {END}) to "
                         f"replace, found {text.count(BEGIN)} and {text.count(END)}")
    results = json.load(open(RESULTS_JSON))
    plot_curves(os.path.join(DOCS, "learning_curves.png"))
    section = "\n".join([
        BEGIN, "",
        f"Every start is seeded (seed {results['episodes_seed']}); policy and autopilot fly the same starts. "
        "Perturbed starts: `mjland.tasks.PERTURBATION` around the case's own start (+-3 m in x, +-2 m in y, "
        "+-1 m in z, +-5 deg of heading, +-1 m/s). land_random draws its own starts. `landed` is the outcome "
        "dict's (on the runway, lateral <= 0.5 m, heading <= 10 deg, roll <= 10 deg, sink <= 1.5 m/s); "
        "\"paper crit.\" is the paper's final height < 0.2 m and lateral error < 0.5 m. \"Not landed: why\" "
        "counts the episodes that did not land by each `landed` limit their touchdown exceeded (an episode "
        "can exceed several) or, without a touchdown, by the border that ended them.", "",
        results_table({k: v for k, v in results.items() if k in TASKS}), "",
        "Training runs (noise-free evaluations during training; curves in docs/curves/):", "",
        training_table(), "",
        "![learning curves](learning_curves.png)", "",
        *_ablation_lines(),
        "![one landing per task](landings.gif)", "",
        END])
    head, rest = text.split(BEGIN, 1)
    with atomic_write(RESULTS_PAGE, "w") as f:
        f.write(head + section + rest.split(END, 1)[1])
    return section


GIF_EVERY, GIF_SCALE, GIF_COLOURS = 8, 0.75, 32   # about 1 MB for four landings
GIF_TRIES = 10   # starts flown to find a landing of the generalist


def landings_gif(path: str, seed: int = REPORT_SEED) -> int:
    """A GIF of one landing per task, two tiles a row, each flown by its shipped policy from the first
    of the seed's starts that it lands (the fixed start for a paper case; the first start when none of
    GIF_TRIES lands, labelled so); returns the frame count."""
    import mjland
    from PIL import Image, ImageDraw
    from mjland import video
    from mjland.policies import observations
    tiles = []
    for task in [t for t in TASKS if os.path.exists(policy_path(t))]:
        env = mjland.load(task, seed=seed, **observations(policy_path(task)))
        policy = mjland.load_policy(policy_path(task), env)
        first = None
        for start in range(1 if task in PAPER else GIF_TRIES):
            trajectory = video.record(env, policy)
            first = first or trajectory
            if trajectory["outcome"]["landed"]:
                break
        else:
            trajectory, start = first, 0
        label = task if task in PAPER else f"{task} start {start}"
        if not trajectory["outcome"]["landed"]:
            label += " (not landed)"
        frames = []
        for frame in video.frames(env, trajectory, chase_size=(180, 240), onboard_scale=1, overlay=False,
                                  every=GIF_EVERY):
            image = Image.fromarray(frame)
            ImageDraw.Draw(image).text((250, 8), label, fill=(255, 255, 255))
            frames.append(np.asarray(image))
        tiles.append(frames)
    length = max(len(t) for t in tiles)
    tiles = [t + [t[-1]] * (length - len(t)) for t in tiles]   # hold each last frame
    if len(tiles) % 2:
        tiles.append([np.zeros_like(tiles[0][0])] * length)
    grid = [np.concatenate([np.concatenate(step[i:i + 2], axis=1) for i in range(0, len(step), 2)], axis=0)
            for step in zip(*tiles)]
    size = (int(grid[0].shape[1] * GIF_SCALE), int(grid[0].shape[0] * GIF_SCALE))
    images = [Image.fromarray(frame).resize(size, Image.BILINEAR).quantize(GIF_COLOURS) for frame in grid]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * GIF_EVERY / video.FPS),
                   loop=0, optimize=True)
    return length


def main(argv):
    commands = ("ship", "curve", "evaluate", "render", "gif")
    if len(argv) != 2 or argv[1] not in commands:
        raise ValueError(f"usage: python -m experiments.results {'|'.join(commands)} [flags]")
    options = flags.FLAGS
    command = argv[1]
    if command in ("ship", "curve") and not options.run:
        raise ValueError(f"{command} needs --run <run directory>")
    if command == "ship":
        if not options.name:
            raise ValueError("ship needs --name (e.g. land_case1)")
        for path in ship(options.run, options.name):
            print(f"wrote {os.path.relpath(path, ROOT)}")
    elif command == "curve":
        print(f"wrote {os.path.relpath(write_curve(options.run), ROOT)}")
    elif command == "evaluate":
        tasks = options.tasks.split(",") if options.tasks else [t for t in TASKS if os.path.exists(policy_path(t))]
        unknown = sorted(set(tasks) - set(TASKS))
        if unknown:
            raise ValueError(f"--tasks: unknown {unknown}; valid: {', '.join(TASKS)}")
        evaluate_all(tasks, options.episodes, options.seed, fly=options.fly)
        print(f"wrote {os.path.relpath(RESULTS_JSON, ROOT)}")
    elif command == "render":
        print(render())
    else:
        frames = landings_gif(os.path.join(DOCS, "landings.gif"), options.seed)
        print(f"wrote docs/landings.gif ({frames} frames)")


if __name__ == "__main__":
    flags.DEFINE_string("run", None, "Run directory (ship, curve).")
    flags.DEFINE_string("name", None, "Name of the shipped policy (ship): policies/<name>.pt.")
    flags.DEFINE_string("tasks", None, "Comma-separated tasks to evaluate (default: every shipped policy).")
    flags.DEFINE_integer("episodes", 100, "Episodes per seeded condition (evaluate).", lower_bound=1)
    flags.DEFINE_integer("seed", REPORT_SEED, "Seed of the starts and turbulence (evaluate, gif).")
    flags.DEFINE_list("fly", list(FLOWN), "Which to fly (evaluate): policy, autopilot; the other's cells stay as "
                      "docs/results.json holds them, from the same seed and episode counts.")
    cli.run(main)
