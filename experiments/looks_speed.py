"""Paired timing of the image env with and without random looks, robust to a shared machine's load.

    python -m experiments.looks_speed --rounds 40 --seconds 0.5 [--json FILE]
    LP_NUM_THREADS=0 python -m experiments.looks_speed --clock thread
    python -m experiments.looks_speed --clock instructions --steps 1504

`mjland.bench env`'s rows "env, image direct 128x128" and "env, image direct, random looks" are the
same two configurations (land_case1, fixed level-trim action, resets counted); here they alternate in
many short rounds (A B, B A, A B, ...: each pair's order flips so a trend in the load favours neither)
and the ratio is taken within each pair. Prints the median ratio of ms/step (looks / default) with its
quartiles; 1.05 is the budget.

`--clock wall` times wall-clock, as the bench does. `--clock thread` times this thread's CPU time: with
LP_NUM_THREADS=0 Mesa's llvmpipe renders in the calling thread, so the whole step counts and the time
other jobs take the cores from it does not.

`--clock instructions` counts instead of timing: each configuration runs in a child process under
valgrind's callgrind (one thread: LP_NUM_THREADS=0 renders in it; no shader cache), once for
`--warm_steps` and once for `--warm_steps + --steps` env steps; the difference of the two counts over
`--steps` is the instructions of a step without the start-up (imports, model, GL context, JIT). A count
is the same whatever else the machine runs; it weighs an instruction the same wherever it waits on
memory, so it complements the timings rather than replacing them. Each child runs about 50 times
slower than natively (minutes each). With `--callgrind_dir` the children's files stay there and the
per-step count is also split by shared object (`callgrind_annotate`'s functions summed), which tells
the renderer's rasteriser from its shader compiler (libLLVM) and from numpy's camera response.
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

CONFIGS = (("default", bench.make_env_direct), ("random looks", bench.make_env_random_looks))


CLOCKS = dict(wall=time.perf_counter, thread=time.thread_time)


def time_per_step(step, seconds: float, clock) -> float:
    """`clock` seconds per call of `step` over about `seconds` of wall-clock."""
    count, deadline, started = 0, time.perf_counter() + seconds, clock()
    while time.perf_counter() < deadline:
        step()
        count += 1
    return (clock() - started) / count


def paired_ratios(rounds: int, seconds: float, clock) -> list:
    """Time per step of random looks over the default's, one ratio per adjacent pair of rounds."""
    state = bench.initial_state()
    steps = {name: make(state) for name, make in CONFIGS}
    for step, _ in steps.values():
        bench.timed_loop(step, 0.5)                # contexts, first frames
    ratios = []
    for pair in range(rounds):
        order = list(steps) if pair % 2 == 0 else list(reversed(steps))
        cost = {name: time_per_step(steps[name][0], seconds, clock) for name in order}
        ratios.append(cost["random looks"] / cost["default"])
    for _, close in steps.values():
        close()
    return ratios


# One thread for the renderer and the maths libraries, no hash randomisation, and no shader cache (a
# child that finds the shaders an earlier one compiled would count less): a count then repeats to
# within a few hundred instructions of 4.5 billion.
DETERMINISTIC_CHILD = dict(LP_NUM_THREADS="0", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0",
                           MESA_SHADER_CACHE_DISABLE="true")


def run_steps(name: str, steps: int):
    """Builds the configuration `name` of CONFIGS and runs `steps` env steps: the child that callgrind counts."""
    step, close = dict(CONFIGS)[name](bench.initial_state())
    for _ in range(steps):
        step()
    close()


def counted_instructions(name: str, steps: int, keep_dir: str = None) -> int:
    """The instructions callgrind counts in a child process that runs `steps` env steps of `name`; with
    `keep_dir`, its callgrind file stays there (`callgrind_annotate FILE` shows where they go)."""
    with tempfile.TemporaryDirectory() as folder:
        out = callgrind_file(keep_dir or folder, name, steps)
        code = f"from experiments.looks_speed import run_steps; run_steps({name!r}, {steps})"
        child = subprocess.run(["valgrind", "--tool=callgrind", "--smc-check=all-non-file",
                                f"--callgrind-out-file={out}", sys.executable, "-c", code],
                               env=dict(os.environ, **DETERMINISTIC_CHILD), capture_output=True, text=True)
        if child.returncode != 0:
            raise RuntimeError(f"callgrind's child for {name!r} failed:\n{child.stderr[-2000:]}")
        with open(out) as f:
            return next(int(line.split()[1]) for line in f if line.startswith("summary:"))


def callgrind_file(keep_dir: str, name: str, steps: int) -> str:
    return os.path.join(keep_dir, f"callgrind.{name.replace(' ', '_')}.{steps}.out")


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


def per_step_by_object(keep_dir: str, warm_steps: int, steps: int) -> dict:
    """{configuration: {shared object: instructions per env step}} from the kept callgrind files."""
    per_step = {}
    for name, _ in CONFIGS:
        short, long = (instructions_by_object(callgrind_file(keep_dir, name, n)) for n in (warm_steps, warm_steps + steps))
        per_step[name] = {obj: (long[obj] - short[obj]) / steps for obj in set(short) | set(long)}
    return per_step


def instructions_per_step(warm_steps: int, steps: int, keep_dir: str = None) -> dict:
    """{configuration: instructions per env step}, from counts after `warm_steps` and `warm_steps + steps`."""
    if shutil.which("valgrind") is None:
        raise SystemExit("--clock instructions needs valgrind on the PATH (Debian's package valgrind)")
    per_step = {}
    for name, _ in CONFIGS:
        short, long = (counted_instructions(name, n, keep_dir) for n in (warm_steps, warm_steps + steps))
        per_step[name] = (long - short) / steps
    return per_step


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=40, help="pairs of rounds")
    parser.add_argument("--seconds", type=float, default=0.5, help="seconds per configuration per round")
    parser.add_argument("--clock", choices=sorted(CLOCKS) + ["instructions"], default="wall",
                        help="wall-clock, this thread's CPU time, or instructions counted by callgrind")
    parser.add_argument("--steps", type=int, default=1504,
                        help="instructions: the env steps counted (1504: eight of the bench's 188-step episodes)")
    parser.add_argument("--warm_steps", type=int, default=20,
                        help="instructions: the steps of the shorter child, whose count is subtracted")
    parser.add_argument("--callgrind_dir", help="instructions: keep the children's callgrind files in this folder")
    parser.add_argument("--json", help="also write the ratios and the machine to this file")
    args = parser.parse_args(argv)
    if args.clock == "instructions":
        if args.callgrind_dir:
            os.makedirs(args.callgrind_dir, exist_ok=True)
        per_step = instructions_per_step(args.warm_steps, args.steps, args.callgrind_dir)
        ratio = per_step["random looks"] / per_step["default"]
        print(f"random looks / default instructions per step: {ratio:.3f} ("
              + ", ".join(f"{name} {count / 1e6:.2f} M" for name, count in per_step.items())
              + f"; the difference of {args.warm_steps} and {args.warm_steps + args.steps} steps under callgrind)")
        if args.json:
            with open(args.json, "w") as f:
                json.dump(dict(clock="instructions", warm_steps=args.warm_steps, steps=args.steps,
                               instructions_per_step=per_step, ratio=ratio, machine=bench.machine()), f, indent=1)
        if args.callgrind_dir:
            by_object = per_step_by_object(args.callgrind_dir, args.warm_steps, args.steps)
            default, looks = by_object["default"], by_object["random looks"]
            added = sorted(set(default) | set(looks), key=lambda obj: default.get(obj, 0) - looks.get(obj, 0))
            print("instructions per step by shared object (M): default, random looks, added")
            for obj in added[:8]:
                print(f"  {default.get(obj, 0) / 1e6:7.2f} {looks.get(obj, 0) / 1e6:7.2f} "
                      f"{(looks.get(obj, 0) - default.get(obj, 0)) / 1e6:+7.2f}  {obj}")
        return
    ratios = paired_ratios(args.rounds, args.seconds, CLOCKS[args.clock])
    low, median, high = statistics.quantiles(ratios, n=4)
    info = bench.machine()
    print(f"random looks / default time per step ({args.clock} clock): median {median:.3f} "
          f"(quartiles {low:.3f}-{high:.3f}) over {len(ratios)} pairs of {args.seconds} s")
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(rounds=args.rounds, seconds=args.seconds, clock=args.clock, ratios=ratios, median=median,
                           quartiles=[low, high], machine=info), f, indent=1)


if __name__ == "__main__":
    main()
