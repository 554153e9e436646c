"""Paired timing of the image env with and without looks, robust to a shared machine's load.

    python -m experiments.looks_speed --rounds 40 --seconds 0.5 [--json FILE]
    LP_NUM_THREADS=0 python -m experiments.looks_speed --clock thread --look random --look fog=light
    python -m experiments.looks_speed --clock instructions --steps 1504

The plain env (no looks) is `mjland.bench`'s row "env, image direct 128x128" (land_case1, fixed level-trim action,
resets counted); each `--look NAME` (default: random, the row "env, image direct, random looks") is the
same env with `look=NAME`. They alternate in many short rounds (the order flips each round, so a trend
in the load favours none) and each look's ratio of ms/step to the plain env's is taken within its round.
Prints each look's median ratio with its quartiles; 1.05 is the budget of random looks. A named look
(`fog=light`, `gain=1.1,noise_sigma=1.5,blur_px=1`) prices one part of what random looks draw.

`--clock wall` times wall-clock, as the bench does. `--clock thread` times this thread's CPU time: with
LP_NUM_THREADS=0 Mesa's llvmpipe renders in the calling thread, so the whole step counts and the time
other jobs take the cores from it does not.

`--clock instructions` counts instead of timing: the plain env and each look run in child processes under
valgrind's callgrind (one thread: LP_NUM_THREADS=0 renders in it; no shader cache), once for
`--warm_steps` and once for `--warm_steps + --steps` env steps; the difference of the two counts over
`--steps` is the instructions of a step without the start-up (imports, model, GL contexts and their
shader compiles, which the looks pay at their first frame). A count is the same whatever else the machine
runs; it weighs an instruction the same wherever it waits on memory, so it complements the timings
rather than replacing them. Each child runs about 50 times slower than natively (minutes each). With
`--callgrind_dir` the children's files stay there and the per-step count is also split by shared object
(`callgrind_annotate`'s functions summed), which tells llvmpipe's rasteriser and its generated shader
code (no object: "???") from its shader compiler (libLLVM) and from numpy's camera response.
"""

import argparse
import collections
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from mjland import bench
from mjland.sim import looks

PLAIN = "none"      # the env without looks (mjland.load's look=None)


def make_env(look: str):
    """`mjland.bench.make_image_env` with `look` (PLAIN: without looks), seeded: every child of a count
    draws the same looks."""
    return bench.make_image_env(look=None if look == PLAIN else look, seed=0)


CLOCKS = dict(wall=time.perf_counter, thread=time.thread_time)


def time_per_step(step, seconds: float, clock) -> float:
    """`clock` seconds per call of `step` over about `seconds` of wall-clock."""
    count, deadline, started = 0, time.perf_counter() + seconds, clock()
    while time.perf_counter() < deadline:
        step()
        count += 1
    return (clock() - started) / count


def paired_ratios(look_names: list, rounds: int, seconds: float, clock) -> dict:
    """{look: time per step over the plain env's, one ratio per round}."""
    names = [PLAIN] + list(look_names)
    steps = {name: make_env(name) for name in names}
    for step, _ in steps.values():
        bench.timed_loop(step, 0.5)                # first frames
    ratios = {look: [] for look in look_names}
    for round_ in range(rounds):
        order = names if round_ % 2 == 0 else list(reversed(names))
        cost = {name: time_per_step(steps[name][0], seconds, clock) for name in order}
        for look in look_names:
            ratios[look].append(cost[look] / cost[PLAIN])
    for _, close in steps.values():
        close()
    return ratios


# One thread for the renderer and the maths libraries, no hash randomisation, and no shader cache (a
# child that finds the shaders an earlier one compiled would count less): a count then repeats to
# within a few hundred instructions of 4.5 billion.
DETERMINISTIC_CHILD = dict(LP_NUM_THREADS="0", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0",
                           MESA_SHADER_CACHE_DISABLE="true")


def run_steps(look: str, steps: int):
    """Builds the env of `look` (PLAIN: without looks) and runs `steps` env steps: the child callgrind counts."""
    step, close = make_env(look)
    for _ in range(steps):
        step()
    close()


def counted_instructions(look: str, steps: int, keep_dir: str = None) -> int:
    """The instructions callgrind counts in a child process that runs `steps` env steps of `look`; with
    `keep_dir`, its callgrind file stays there (`callgrind_annotate FILE` shows where they go)."""
    with tempfile.TemporaryDirectory() as folder:
        out = callgrind_file(keep_dir or folder, look, steps)
        code = f"from experiments.looks_speed import run_steps; run_steps({look!r}, {steps})"
        child = subprocess.run(["valgrind", "--tool=callgrind", "--smc-check=all-non-file",
                                f"--callgrind-out-file={out}", sys.executable, "-c", code],
                               env=dict(os.environ, **DETERMINISTIC_CHILD), capture_output=True, text=True)
        if child.returncode != 0:
            raise RuntimeError(f"callgrind's child for {look!r} failed:\n{child.stderr[-2000:]}")
        with open(out) as f:
            return next(int(line.split()[1]) for line in f if line.startswith("summary:"))


def callgrind_file(keep_dir: str, look: str, steps: int) -> str:
    return os.path.join(keep_dir, f"callgrind.{re.sub(r'[^A-Za-z0-9.]+', '_', look)}.{steps}.out")


def instructions_by_object(path: str) -> collections.Counter:
    """{shared object: instructions} of a callgrind file, summed over `callgrind_annotate`'s functions."""
    listing = subprocess.run(["callgrind_annotate", "--inclusive=no", "--threshold=100", path],
                             capture_output=True, text=True, check=True).stdout
    totals = collections.Counter()
    for line in listing.splitlines():
        count = re.match(r"\s*([\d,]+) \(\s*[\d.]+%\)\s+(.*)$", line)
        if count and "PROGRAM TOTALS" not in line:
            where = re.search(r"\[([^\]]*)\]\s*$", count.group(2))
            totals[os.path.basename(where.group(1)) if where else "?"] += int(count.group(1).replace(",", ""))
    return totals


def per_step_by_object(names: list, keep_dir: str, warm_steps: int, steps: int) -> dict:
    """{name: {shared object: instructions per env step}} from the kept callgrind files."""
    per_step = {}
    for name in names:
        short, long = (instructions_by_object(callgrind_file(keep_dir, name, n)) for n in (warm_steps, warm_steps + steps))
        per_step[name] = {obj: (long[obj] - short[obj]) / steps for obj in set(short) | set(long)}
    return per_step


def instructions_per_step(names: list, warm_steps: int, steps: int, keep_dir: str = None) -> dict:
    """{name: instructions per env step}, from counts after `warm_steps` and `warm_steps + steps`."""
    if shutil.which("valgrind") is None:
        raise SystemExit("--clock instructions needs valgrind on the PATH (Debian's package valgrind)")
    per_step = {}
    for name in names:
        short, long = (counted_instructions(name, n, keep_dir) for n in (warm_steps, warm_steps + steps))
        per_step[name] = (long - short) / steps
    return per_step


def count_instructions(args) -> None:
    """--clock instructions: prints (and with --json writes) each look's instructions a step against the plain env's."""
    if args.callgrind_dir:
        os.makedirs(args.callgrind_dir, exist_ok=True)
    names = [PLAIN] + args.look
    per_step = instructions_per_step(names, args.warm_steps, args.steps, args.callgrind_dir)
    ratios = {look: per_step[look] / per_step[PLAIN] for look in args.look}
    for look, ratio in ratios.items():
        print(f"{look} / plain instructions per step: {ratio:.3f} ({per_step[look] / 1e6:.2f} M against "
              f"{per_step[PLAIN] / 1e6:.2f} M; the difference of {args.warm_steps} and "
              f"{args.warm_steps + args.steps} steps under callgrind)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(clock="instructions", warm_steps=args.warm_steps, steps=args.steps,
                           instructions_per_step=per_step, ratios=ratios, machine=bench.machine()), f, indent=1)
    if args.callgrind_dir:
        by_object = per_step_by_object(names, args.callgrind_dir, args.warm_steps, args.steps)
        plain = by_object[PLAIN]
        for look in args.look:
            counts = by_object[look]
            added = sorted(set(plain) | set(counts), key=lambda obj: plain.get(obj, 0) - counts.get(obj, 0))
            print(f"instructions per step by shared object (M): plain, {look}, added")
            for obj in added[:8]:
                print(f"  {plain.get(obj, 0) / 1e6:7.2f} {counts.get(obj, 0) / 1e6:7.2f} "
                      f"{(counts.get(obj, 0) - plain.get(obj, 0)) / 1e6:+7.2f}  {obj}")


def time_looks(args) -> None:
    """--clock wall or thread: prints (and with --json writes) each look's paired time ratio to the plain env."""
    ratios = paired_ratios(args.look, args.rounds, args.seconds, CLOCKS[args.clock])
    info = bench.machine()
    summary = {}
    for look, values in ratios.items():
        low, median, high = statistics.quantiles(values, n=4)
        summary[look] = dict(median=median, quartiles=[low, high])
        print(f"{look} / plain time per step ({args.clock} clock): median {median:.3f} "
              f"(quartiles {low:.3f}-{high:.3f}) over {len(values)} rounds of {args.seconds} s")
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(rounds=args.rounds, seconds=args.seconds, clock=args.clock, ratios=ratios,
                           summary=summary, machine=info), f, indent=1)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=40, help="rounds, each timing the plain env and every look")
    parser.add_argument("--seconds", type=float, default=0.5, help="seconds per configuration per round")
    parser.add_argument("--clock", choices=sorted(CLOCKS) + ["instructions"], default="wall",
                        help="wall-clock, this thread's CPU time, or instructions counted by callgrind")
    parser.add_argument("--look", action="append",
                        help="a look of mjland.load compared with the plain env (repeatable; default: random)")
    parser.add_argument("--steps", type=int, default=1504,
                        help="instructions: the env steps counted (1504: eight of the bench's 188-step episodes)")
    parser.add_argument("--warm_steps", type=int, default=20,
                        help="instructions: the steps of the shorter child, whose count is subtracted")
    parser.add_argument("--callgrind_dir", help="instructions: keep the children's callgrind files in this folder")
    parser.add_argument("--json", help="also write the ratios and the machine to this file")
    args = parser.parse_args(argv)
    args.look = args.look or ["random"]
    for look in args.look:
        try:
            looks.resolve(look)
        except ValueError as error:
            parser.error(f"--look {look!r}: {error}")
    if args.clock == "instructions":
        count_instructions(args)
    else:
        time_looks(args)


if __name__ == "__main__":
    main()
