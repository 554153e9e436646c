"""Landings per policy in the default look, each held-out look and each photometric sweep point.

    python -m experiments.looks_report --policy policies/land_random.pt --policy autopilot \\
        --episodes 10 --seed 100 --out docs/looks
    python -m experiments.looks_report --policy land_case1:policies/land_case1.pt --perturb \\
        --episodes 4 --seed 100 --out docs/looks/cases

A policy is a spec of `mjland.load_policy`, flown on `--task`, or `TASK:SPEC` to fly it on TASK. Every
policy flies the same seeded episodes (`mjland.evaluate.evaluate_policy`) in each look: 'default', the held-out
looks of `mjland.sim.looks.HELD_OUT` and the sweep `mjland.sim.looks.SWEEP` (or `--looks`). Writes, in
`--out`: looks.md (policy x look: landed and the mean lateral error at touchdown), looks.json (every
summary, the command, the machine and the wall-clock) and sweep.png (landed share along each sweep).
The autopilot flies on the privileged state: its row shows the looks leave the flights themselves alone.
`--workers N` flies N (policy, look) cells at a time in processes of their own, one torch thread and one
llvmpipe render thread each (`LP_NUM_THREADS`, unless set); the cells are the same as one process gives,
in the same order (each cell's episodes are seeded alike).
"""

import argparse
import collections
import json
import multiprocessing
import os
import platform
import shlex
import sys
import time

from mjland.bench import markdown_table
from mjland.evaluate import evaluate_policy
from mjland.files import atomic_write_json
from mjland.sim import looks
from mjland.training.rundir import cpu_model

DEFAULT_LOOKS = ("default",) + tuple(looks.HELD_OUT) + looks.SWEEP
SWEEP_BASELINE = dict(gain=1.0, contrast=1.0, noise_sigma=0.0, gamma=1.0)   # the default look's camera


def parse_policy(text: str, task: str) -> tuple:
    """(task, policy spec) of a --policy value: SPEC or TASK:SPEC."""
    head, separator, tail = text.partition(":")
    return (head, tail) if separator and head.startswith("land_") else (task, text)


def fly_cell(cell: tuple) -> dict:
    """One (task, policy, look, episodes, seed, perturb) cell: dict(task, policy, look, summary, wall_s)."""
    task, policy, look, episodes, seed, perturb = cell
    started = time.perf_counter()
    result = evaluate_policy(task, policy, episodes, seed, perturb=perturb, look=look)
    return dict(task=task, policy=policy, look=look, summary=result["summary"], wall_s=time.perf_counter() - started)


def _one_thread_each():
    """A worker's initializer: N workers on N cores, so more threads each would only contend. Mesa reads
    LP_NUM_THREADS when the worker's first GL context is made, after this."""
    import torch
    torch.set_num_threads(1)
    os.environ.setdefault("LP_NUM_THREADS", "1")


def fly_all(policies, look_names, episodes, seed, perturb, workers: int = 1):
    """Evaluates each (task, policy) in each look, in `workers` processes; yields `fly_cell`'s dicts in
    the order policy by policy, look by look, whatever order they finish in."""
    cells = [(task, policy, look, episodes, seed, perturb) for task, policy in policies for look in look_names]
    if workers == 1:
        yield from map(fly_cell, cells)
        return
    with multiprocessing.get_context("spawn").Pool(workers, initializer=_one_thread_each) as pool:
        yield from pool.imap(fly_cell, cells)


def landed_cell(summary) -> str:
    """'landed/N; T down, lateral L m': the touchdowns' mean lateral error (none: no touchdown)."""
    episodes = summary["episodes"]
    landed = round(summary["success_rate"] * episodes)
    touchdowns = round(summary["terminated_by"].get("touchdown", 0.0) * episodes)
    lateral = summary["lateral_error"]
    return f"{landed}/{episodes}" + ("" if lateral is None else f"; {touchdowns} down, lateral {lateral['mean']:.2f} m")


def markdown(rows, look_names) -> str:
    """Policy x look table: landed of N and the mean lateral error at touchdown (m)."""
    by_policy = collections.OrderedDict()
    for row in rows:
        by_policy.setdefault((row["task"], row["policy"]), {})[row["look"]] = row["summary"]
    header = ["look"] + [f"{policy} ({task})" for task, policy in by_policy]
    return markdown_table(header, [[look] + [landed_cell(summaries[look]) if look in summaries else "-"
                                             for summaries in by_policy.values()] for look in look_names])


def sweep_points(look_names) -> dict:
    """{field: [(value, look name)]} of the single-field looks, the default added at its baseline."""
    points = collections.defaultdict(list)
    for name in look_names:
        field, separator, value = name.partition("=")
        if separator and "," not in name and field in SWEEP_BASELINE:
            points[field].append((float(value), name))
    for field, values in points.items():
        values.append((SWEEP_BASELINE[field], "default"))
        values.sort()
    return dict(points)


def short_names(paths) -> dict:
    """{path: the fewest trailing components of it that no other path ends with}: the legend's names
    ('policy.pt' of two runs become 'run-a/policy.pt' and 'run-b/policy.pt')."""
    parts = {path: os.path.normpath(path).split(os.sep) for path in paths}
    names = {}
    for path, components in parts.items():
        for k in range(1, len(components) + 1):
            tail = components[-k:]
            if all(other[-k:] != tail for other_path, other in parts.items() if other_path != path):
                break
        names[path] = "/".join(tail)
    return names


def plot_sweep(rows, look_names, path) -> None:
    """Landed share along each sweep field, one line per policy (nothing without sweep looks)."""
    points = sweep_points(look_names)
    if not points:
        return
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    rates = {(row["task"], row["policy"], row["look"]): row["summary"]["success_rate"] for row in rows}
    policies = list(dict.fromkeys((row["task"], row["policy"]) for row in rows))
    names = short_names([policy for _, policy in policies])
    legend_rows = -(-len(policies) // 2)
    legend_height = 0.25 * legend_rows + 0.1     # inches below the plots, where long names fit
    figure, axes = plt.subplots(1, len(points), figsize=(3.2 * len(points), 2.8 + legend_height), sharey=True,
                                squeeze=False)
    for axis, (field, values) in zip(axes[0], points.items()):
        for task, policy in policies:
            measured = [(value, rates[(task, policy, name)]) for value, name in values
                        if (task, policy, name) in rates]
            if measured:
                axis.plot(*zip(*measured), marker="o", label=f"{names[policy]} ({task})")
        axis.set_xlabel(field)
        axis.set_ylim(-0.05, 1.05)
        axis.grid(alpha=0.3)
    axes[0][0].set_ylabel("landed share")
    legend = {}     # every policy once, also one measured along some sweeps only
    for axis in axes[0]:
        legend.update(zip(*reversed(axis.get_legend_handles_labels())))
    figure.legend(list(legend.values()), list(legend), loc="lower center", ncol=2, fontsize=7, frameon=False)
    figure.tight_layout(rect=(0, legend_height / (2.8 + legend_height), 1, 1))
    figure.savefig(path, dpi=80)
    plt.close(figure)


def write_outputs(report: dict, out: str) -> None:
    """looks.md and sweep.png of a report (the contents of looks.json)."""
    rows = report["results"]
    look_names = list(dict.fromkeys(row["look"] for row in rows))
    starts = f"seed {report['seed']}" + (", starts perturbed" if report["perturb"] else "")
    machine = report["machine"]
    with open(os.path.join(out, "looks.md"), "w") as f:
        f.write(f"# Landings by look\n\n`{report['command']}`\n\nEach cell: landed of {report['episodes']} "
                f"({starts}); the episodes that touched down and their mean lateral error at touchdown. "
                f"{machine['cpu']}, {machine['cpu_count']} CPUs (shared with other jobs), "
                f"{report['wall_s']:.0f} s wall-clock.\n\n{markdown(rows, look_names)}\n")
    plot_sweep(rows, look_names, os.path.join(out, "sweep.png"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", action="append", help="SPEC or TASK:SPEC (repeatable)")
    parser.add_argument("--task", default="land_random", help="task of the policies given without one")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--perturb", action="store_true", help="draw the starts around each task's own")
    parser.add_argument("--looks", help="looks separated by ';' (default: default, the held-out looks, the sweep)")
    parser.add_argument("--out", required=True, help="directory for looks.md, looks.json, sweep.png (made if absent)")
    parser.add_argument("--from_json", action="store_true", help="fly nothing: rewrite looks.md and sweep.png "
                        "from the looks.json in --out")
    parser.add_argument("--workers", type=int, default=1, help="cells flown at a time, each in its own process")
    args = parser.parse_args(argv)
    if args.from_json:
        with open(os.path.join(args.out, "looks.json")) as f:
            write_outputs(json.load(f), args.out)
        return
    if not args.policy:
        raise ValueError("give at least one --policy (or --from_json)")
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    look_names = list(args.looks.split(";")) if args.looks else list(DEFAULT_LOOKS)
    for name in look_names:
        looks.resolve(name)                  # a bad name fails now, not after an hour of flying
    policies = [parse_policy(text, args.task) for text in args.policy]
    os.makedirs(args.out, exist_ok=True)
    report = dict(command="python -m experiments.looks_report " + shlex.join(sys.argv[1:] if argv is None else argv),
                  machine=dict(cpu=cpu_model(), cpu_count=os.cpu_count(), python=platform.python_version()),
                  episodes=args.episodes, seed=args.seed, perturb=args.perturb, wall_s=0.0,
                  results=[])
    started = time.perf_counter()
    for row in fly_all(policies, look_names, args.episodes, args.seed, args.perturb, args.workers):
        report["results"].append(row)
        report["wall_s"] = time.perf_counter() - started
        print(f"{row['task']} {row['policy']} {row['look']}: {landed_cell(row['summary'])} ({row['wall_s']:.0f} s)",
              flush=True)
        atomic_write_json(report, os.path.join(args.out, "looks.json"))   # as it goes: a partial run counts
    write_outputs(report, args.out)
    print(markdown(report["results"], look_names))
    print(f"wrote {args.out}/looks.md, looks.json, sweep.png ({report['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
