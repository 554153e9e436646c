"""The recipe over seeds: each run's chosen policy on the report's starts, and the spread over seeds.

    python -m experiments.seeds --runs 'runs/land_case*-recipe-seed*,runs/land_case1-paper-seed0' \\
        --out docs/seeds [--episodes 100] [--seed 100]

For every run directory the patterns name (those holding a `flags.json` and a `policy.pt`), its
`policy.pt` (the policy the run chose by its own validation rule) flies the report's starts:
`--episodes` perturbed starts of seed `--seed` for a case, random starts for `land_random`, and the
fixed start of its case (of each case, for `land_random`). A run's mark is met when it lands at least
`MARK_LANDED` of the report's starts and every fixed start within the paper's final height and lateral
error. `<out>/seeds.md`, `seeds.json` and `seeds_curves.png` then hold one row per run (landed with a
95% Wilson interval, fixed-start errors, wall-clock and env steps to the first validation landing and
to the chosen policy), one row per task and preset (median and worst seed), and the validation curves
of each task and preset (median over seeds and min-max band). A run already flown with the same
policy, starts and episodes is read back from `seeds.json`, not flown again.
"""

import glob
import os

from absl import flags

from mjland import cli
from mjland.bench import markdown_table
from mjland import evaluate as evaluation
from mjland.files import atomic_write, atomic_write_json, read_json
from mjland.training import rundir
from experiments.results import PAPER, REPORT_SEED

REPORT_MD, REPORT_JSON, REPORT_PNG = "seeds.md", "seeds.json", "seeds_curves.png"
MARK_LANDED = 0.95   # issue 21's mark: the share of the report's starts every seed's policy lands


def run_directories(patterns: list) -> list:
    """The run directories (holding flags.json and policy.pt) that the glob patterns match, by name; a
    pattern matching none is an error."""
    paths = set()
    for pattern in patterns:
        matched = [p for p in glob.glob(pattern)
                   if os.path.exists(os.path.join(p, rundir.FLAGS)) and os.path.exists(os.path.join(p, rundir.RESULT))]
        if not matched:
            raise ValueError(f"--runs {pattern!r}: matches no run directory holding {rundir.FLAGS} and {rundir.RESULT}")
        paths.update(os.path.normpath(p) for p in matched)
    return sorted(paths, key=os.path.basename)


def fixed_starts(task: str) -> list:
    """The cases whose fixed start a task's policy is judged on: its own, or each case's for land_random."""
    return list(PAPER) if task == "land_random" else [task]


def within_paper(case: str, summary: dict) -> bool:
    """The fixed start landed within the paper's final height and lateral error for its case."""
    height, lateral = PAPER[case]
    return (summary["success_rate"] == 1 and summary["final_height"]["mean"] < height
            and summary["lateral_error"]["mean"] < lateral)


def fly(path: str, task: str, episodes: int, seed: int) -> dict:
    """The run's policy.pt on the report's starts and on the fixed start(s)."""
    policy = os.path.join(path, rundir.RESULT)
    starts = evaluation.evaluate_policy(task, policy, episodes, seed, perturb=task != "land_random")["summary"]
    fixed = {case: evaluation.evaluate_policy(case, policy, 1, seed)["summary"] for case in fixed_starts(task)}
    return dict(starts=starts, fixed=fixed)


def run_row(path: str, episodes: int, seed: int, flown: dict, progress=print) -> dict:
    """One run's row: its training summary (`experiments.sweep.trial_summary`) and its policy's flights,
    reusing `flown` (an earlier report's row) when it flew the same policy on the same starts."""
    from experiments import sweep   # here, with torch: a flag error needs neither
    from mjland.agent.checkpoint import load_policy_file
    row = sweep.trial_summary(path)
    policy_step = load_policy_file(os.path.join(path, rundir.RESULT))["step"]
    key = dict(policy_step=policy_step, report_episodes=episodes, report_seed=seed)
    if flown and all(flown.get(k) == v for k, v in key.items()):
        flights = flown["flights"]
    else:
        progress(f"{row['name']}: flying policy.pt (env step {policy_step}) on {episodes} starts of seed {seed}")
        flights = fly(path, row["task"], episodes, seed)
    landings = round(flights["starts"]["success_rate"] * episodes)
    row.update(key, flights=flights, landings=landings, landed_ci=sweep.wilson_interval(landings, episodes),
               fixed_within_paper=all(within_paper(case, s) for case, s in flights["fixed"].items()),
               machine=read_json(os.path.join(path, rundir.FLAGS), rundir.FLAGS)["versions"]["machine"])
    row["mark_met"] = row["fixed_within_paper"] and landings >= MARK_LANDED * episodes
    return row


def group_rows(rows: list) -> list:
    """Per task and preset: the seeds, the median and worst seed's landed rate, the marks met, wall-clock."""
    from experiments import sweep
    groups = {}
    for row in rows:
        groups.setdefault((row["task"], row["agent"]), []).append(row)
    return [dict(task=task, agent=agent, seeds=[r["seed"] for r in members],
                 landed_rate=sweep.spread([r["landings"] / r["report_episodes"] for r in members]),
                 marks_met=sum(r["mark_met"] for r in members),
                 wall_s=sweep.spread([r["wall_s"] for r in members]),
                 chosen_wall_s=sweep.spread([r["chosen"]["wall_s"] if r["chosen"] else None for r in members]))
            for (task, agent), members in groups.items()]


def markdown(report: dict) -> str:
    """The runs table and the over-seeds table."""
    def cell(value, style="{:.0f}"):
        return "-" if value is None else style.format(value)

    def fixed_cell(fixed):
        return "; ".join(f"{case[-5:]}: {'landed' if s['success_rate'] else 'not landed'} "
                         f"{cell((s['final_height'] or {}).get('mean'), '{:.2f}')} / "
                         f"{cell((s['lateral_error'] or {}).get('mean'), '{:.2f}')}"
                         f" (< {PAPER[case][0]} / < {PAPER[case][1]})" for case, s in fixed.items())

    def stats(s, style, worst="min"):   # the worst seed: the fewest landings, the longest wall-clock
        return "-" if s is None else f"{style.format(s['median'])} ({style.format(s[worst])})"

    runs = markdown_table(
        ["run", "status", "env steps", "wall s", "report starts landed", "95% CI",
         "fixed start: final height / lateral m", "first validation landing: env steps / wall s",
         "chosen policy: env steps / wall s", "mark"],
        [[r["name"], r["status"], str(r["env_steps"]), f"{r['wall_s']:.0f}", f"{r['landings']}/{r['report_episodes']}",
          f"{r['landed_ci'][0]:.0%}-{r['landed_ci'][1]:.0%}", fixed_cell(r["flights"]["fixed"]),
          f"{cell((r['first_landing'] or {}).get('step'))} / {cell((r['first_landing'] or {}).get('wall_s'))}",
          f"{cell((r['chosen'] or {}).get('step'))} / {cell((r['chosen'] or {}).get('wall_s'))}",
          "met" if r["mark_met"] else "missed"] for r in report["runs"]])
    groups = markdown_table(
        ["task", "preset", "seeds", "landed on the report's starts", "marks met", "run wall s",
         "chosen policy's wall s"],
        [[g["task"], g["agent"], ",".join(str(s) for s in g["seeds"]), stats(g["landed_rate"], "{:.1%}"),
          f"{g['marks_met']}/{len(g['seeds'])}", stats(g["wall_s"], "{:.0f}", "max"),
          stats(g["chosen_wall_s"], "{:.0f}", "max")]
         for g in report["groups"]])
    machines = ", ".join(sorted({r["machine"] for r in report["runs"]}))
    return "\n".join([
        "# The recipe over seeds", "",
        f"Rebuild with `{report['command']}`. Each run's `policy.pt`, chosen inside the run by its validation "
        f"rule, flies {report['episodes']} starts of seed {report['seed']} (perturbed for a case, random for "
        f"land_random) and the fixed start(s); the mark: at least {MARK_LANDED:.0%} landed and every fixed start "
        f"within the paper's final height / lateral error (m). Trained on: {machines}.", "",
        runs, "", "## Over seeds: median (worst)", "", groups, ""])


def write_report(paths: list, out: str, episodes: int, seed: int, command: str, progress=print) -> dict:
    """Flies (or reads back) every run, writes seeds.md, seeds.json and seeds_curves.png in `out`."""
    from experiments import sweep
    os.makedirs(out, exist_ok=True)
    earlier_path = os.path.join(out, REPORT_JSON)
    earlier = {}
    if os.path.exists(earlier_path):
        earlier = {r["name"]: r for r in read_json(earlier_path, REPORT_JSON)["runs"]}
    rows = [run_row(path, episodes, seed, earlier.get(os.path.basename(path)), progress) for path in paths]
    report = dict(command=command, episodes=episodes, seed=seed, runs=rows, groups=group_rows(rows))
    atomic_write_json(report, earlier_path)
    with atomic_write(os.path.join(out, REPORT_MD), "w") as f:
        f.write(markdown(report))
    curves = {}
    for path, row in zip(paths, rows):
        if row["validations"]:
            curves.setdefault(f"{row['task']} {row['agent']}", []).append(sweep.read_validations(path))
    if curves:
        sweep.plot_curves(curves, os.path.join(out, REPORT_PNG))
    return report


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    values = flags.FLAGS
    if not values.runs or not values.out:
        raise ValueError("--runs and --out are required")
    command = (f"python -m experiments.seeds --runs '{','.join(values.runs)}' --out {values.out} "
               f"--episodes {values.episodes} --seed {values.seed}")
    report = write_report(run_directories(values.runs), values.out, values.episodes, values.seed, command)
    for g in report["groups"]:
        print(f"{g['task']} {g['agent']}: seeds {g['seeds']}, landed median {g['landed_rate']['median']:.1%} "
              f"(worst {g['landed_rate']['min']:.1%}), marks met {g['marks_met']}/{len(g['seeds'])}")
    print(f"report: {os.path.join(values.out, REPORT_MD)}, {REPORT_JSON}, {REPORT_PNG}")
    return 0


if __name__ == "__main__":
    flags.DEFINE_list("runs", None, "Glob patterns of run directories (comma-separated).")
    flags.DEFINE_string("out", None, "Directory of the report (seeds.md, seeds.json, seeds_curves.png).")
    flags.DEFINE_integer("episodes", 100, "Report starts per run.", lower_bound=1)
    flags.DEFINE_integer("seed", REPORT_SEED, "Seed of the report's starts.")
    cli.run(main)
