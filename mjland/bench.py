"""Throughput benchmarks: how fast the mjland environment steps, against a bare MuJoCo floor.

    python -m mjland.bench env [--seconds 1.5] [--rounds 5] [--json FILE]

`env` measures, on land_case1 flown with a fixed level-trim action
(`mjland.sim.aero.level_trim(10.0)`: elevator and throttle, other surfaces 0;
an episode that ends is reset, and the reset counts in the time), one "step" being
one control step of 0.04 s = 10 physics substeps of 4 ms:

  bare mj_step x10        `mujoco.mj_step(nstep=10)` on runway.xml, no aerodynamics, no pixels.
  physics.step(10)        `LandingPhysics.step(10)`: the same plus the per-substep Python aerodynamics;
                          the difference to the row above is the aero overhead.
  env, no observation     everything `control.Environment.step` does except `get_observation`
                          (before_step, physics.step, after_step, get_reward, get_termination, resets).
  floor                   bare MuJoCo on the same scene: mj_step x10 + one 128x128 `mujoco.Renderer`
                          frame of camera 'onboard' (geom group 2 hidden) + greyscale. This is the
                          cheapest an image env can be on this machine.
  env, image direct       `mjland.load('land_case1')`, full `env.step` (128x128 rendered directly).
  env, image paper        `image_pipeline='paper'`: 640x480 render -> grey -> resize to 128x128.

How to read it: rounds of `--seconds` per configuration are interleaved (A B C ... A B C ...)
so that load on a shared machine hits all configurations alike; the table gives the median
steps/s over rounds with the min-max range, the median's ms/step, and the ratio of that
ms/step to the floor's. A direct image env near 1x the floor spends its time in MuJoCo
and the renderer; the paper pipeline's ratio is the price of rendering 640x480.
Absolute numbers depend on the CPU and the GL backend (printed); compare ratios within one run.
"""

import argparse
import json
import os
import platform
import shlex
import statistics
import sys
import time
from importlib import metadata

import mjland  # noqa: F401  (sets MUJOCO_GL=egl before mujoco/dm_control load)

import mujoco
import numpy as np

from mjland.sim import aero
from mjland.sim.physics import ACTUATORS, asset_path
from mjland.sim.rendering import AIRCRAFT_GROUP, IMAGE_SIZE, to_grey
from mjland.tasks import TIME_LIMIT

TASK = "land_case1"
TRIM_SPEED = 10.0           # m/s, the land_case1 start speed
BARE_RESET_X = 50.0         # m: the bare loops restart where the env's episode ends (x border)
FLOOR = "floor: mj_step x10 + render 128 + grey"


def trim_action() -> np.ndarray:
    """The fixed action: level-trim elevator and throttle at 10 m/s, other surfaces neutral."""
    trim = aero.level_trim(TRIM_SPEED)
    action = np.zeros(len(ACTUATORS))
    action[ACTUATORS.index("elevator")] = trim["elevator"]
    action[ACTUATORS.index("throttle")] = trim["throttle"]
    return action


def timed_loop(step, seconds: float) -> tuple:
    """Calls `step()` (which returns True when it reset) for about `seconds`; returns (steps, elapsed, resets)."""
    steps = resets = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        resets += bool(step())
        steps += 1
        now = time.perf_counter()
        if now >= deadline:
            return steps, now - start, resets


# -- configurations: each maker returns a zero-argument `step` callable -----------------------

def initial_state() -> dict:
    """qpos, qvel, act, ctrl of a land_case1 episode start (from the task, without rendering)."""
    env = mjland.load(TASK)
    physics = env.physics
    with physics.reset_context():
        env.task.initialize_episode(physics)
    physics.set_control(trim_action())
    data = physics.data
    return dict(qpos=data.qpos.copy(), qvel=data.qvel.copy(), act=data.act.copy(), ctrl=data.ctrl.copy())


def _bare(state: dict):
    """A bare MjModel/MjData of runway.xml, and a function that resets the data to `state`."""
    model = mujoco.MjModel.from_xml_path(str(asset_path("runway.xml")))
    # Without aerodynamics the aircraft would fall and the camera would film other views than the
    # trimmed env's: with gravity off it coasts at the start's height and speed, like the env.
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)

    def reset():
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.act[:], data.ctrl[:] = (
            state["qpos"], state["qvel"], state["act"], state["ctrl"])
        mujoco.mj_forward(model, data)

    reset()
    return model, data, reset


def make_bare_physics(state: dict):
    """10 `mj_step` substeps without aerodynamics or pixels (reset at the x border)."""
    model, data, reset = _bare(state)

    def step():
        mujoco.mj_step(model, data, nstep=10)
        if data.qpos[0] > BARE_RESET_X:
            reset()
            return True
        return False
    return step, lambda: None


def make_floor(state: dict):
    """The floor: 10 `mj_step` substeps + one 128x128 onboard frame + greyscale (reset at the x border)."""
    model, data, reset = _bare(state)
    renderer = mujoco.Renderer(model, IMAGE_SIZE, IMAGE_SIZE)
    option = mujoco.MjvOption()
    option.geomgroup[AIRCRAFT_GROUP] = 0

    def step():
        mujoco.mj_step(model, data, nstep=10)
        renderer.update_scene(data, camera="onboard", scene_option=option)
        to_grey(renderer.render())
        if data.qpos[0] > BARE_RESET_X:
            reset()
            return True
        return False
    return step, renderer.close


def _task_reset(env):
    with env.physics.reset_context():
        env.task.initialize_episode(env.physics)


def make_aero_physics(state: dict):
    """`LandingPhysics.step(10)` (per-substep Python aerodynamics), no task, no pixels."""
    env = mjland.load(TASK)
    physics, action = env.physics, trim_action()
    _task_reset(env)
    physics.set_control(action)

    def step():
        physics.step(10)
        if physics.position()[0] > BARE_RESET_X:
            _task_reset(env)
            physics.set_control(action)
            return True
        return False
    return step, lambda: None


def make_env_no_observation(state: dict):
    """`control.Environment.step` minus `get_observation`, through the public task/physics API."""
    env = mjland.load(TASK)
    task, physics, action = env.task, env.physics, trim_action()
    n_sub_steps = int(round(env.control_timestep() / physics.timestep()))
    step_limit = int(round(TIME_LIMIT / env.control_timestep()))   # the environment's truncation
    count = [0]
    _task_reset(env)

    def step():
        task.before_step(action, physics)
        physics.step(n_sub_steps)
        task.after_step(physics)
        task.get_reward(physics)
        count[0] += 1
        over = task.get_termination(physics) is not None or count[0] >= step_limit
        if over:
            count[0] = 0
            _task_reset(env)
        return over
    return step, lambda: None


def _make_image_env(**options):
    env = mjland.load(TASK, **options)
    action = trim_action()
    env.reset()

    def step():
        if env.step(action).last():
            env.reset()
            return True
        return False
    return step, env.close


def make_env_direct(state: dict):
    """Full `env.step` of `mjland.load('land_case1')` (128x128 rendered directly)."""
    return _make_image_env()


def make_env_paper(state: dict):
    """Full `env.step` with `image_pipeline='paper'` (640x480 -> grey -> 128x128)."""
    return _make_image_env(image_pipeline="paper")


CONFIGS = (
    ("bare mj_step x10 (no aero, no pixels)", make_bare_physics),
    ("physics.step(10) (aero, no pixels)", make_aero_physics),
    ("env, no observation (physics only)", make_env_no_observation),
    (FLOOR, make_floor),
    ("env, image direct 128x128", make_env_direct),
    ("env, image paper 640x480 -> 128", make_env_paper),
)


# -- measurement and report -------------------------------------------------------------

def measure(configs, seconds: float, rounds: int, warmup: float = 0.2) -> dict:
    """Interleaved rounds over `configs`; returns {name: dict(samples, resets)} with steps/s samples."""
    state = initial_state()
    runners = {}
    for name, make in configs:
        step, close = make(state)
        timed_loop(step, warmup)            # first frames, lazy renderers, caches
        runners[name] = (step, close)
    results = {name: dict(samples=[], resets=0, steps=0) for name in runners}
    for _ in range(rounds):
        for name, (step, _) in runners.items():
            steps, elapsed, resets = timed_loop(step, seconds)
            results[name]["samples"].append(steps / elapsed)
            results[name]["resets"] += resets
            results[name]["steps"] += steps
    for _, close in runners.values():
        close()
    return results


def summarise(results: dict) -> dict:
    """Adds median, min, max steps/s, ms/step (of the median) and ratio to the floor."""
    for entry in results.values():
        samples = entry["samples"]
        entry.update(median=statistics.median(samples), min=min(samples), max=max(samples))
        entry["ms_per_step"] = 1000.0 / entry["median"]
    floor = results[FLOOR]["ms_per_step"]
    for entry in results.values():
        entry["ratio_to_floor"] = entry["ms_per_step"] / floor
    return results


def machine() -> dict:
    """The machine and software the numbers come from."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return dict(cpu=cpu or platform.machine(), uname=" ".join(p for p in platform.uname() if p), cpu_count=os.cpu_count(),
                python=platform.python_version(), mujoco=mujoco.__version__,
                dm_control=metadata.version("dm_control"), MUJOCO_GL=os.environ.get("MUJOCO_GL", "unset"),
                LP_NUM_THREADS=os.environ.get("LP_NUM_THREADS", "unset"))


def table(results: dict) -> str:
    """The results as a markdown table."""
    rows = ["| configuration | steps/s median | range | ms/step | ratio to floor |", "|---|---|---|---|---|"]
    for name, e in results.items():
        rows.append(f"| {name} | {e['median']:.0f} | {e['min']:.0f}-{e['max']:.0f} | "
                    f"{e['ms_per_step']:.3f} | {e['ratio_to_floor']:.2f}x |")
    return "\n".join(rows)


def run_env(args) -> int:
    """The `env` subcommand: measure, print the table, the ratios and the machine; optionally write JSON."""
    command = "python -m mjland.bench " + shlex.join(sys.argv[1:])
    print(f"Measuring {len(CONFIGS)} configurations, {args.rounds} interleaved rounds x {args.seconds} s "
          f"(~{len(CONFIGS) * args.rounds * args.seconds:.0f} s) ...", flush=True)
    results = summarise(measure(CONFIGS, args.seconds, args.rounds))
    info = machine()
    floor = results[FLOOR]["ms_per_step"]
    direct = results["env, image direct 128x128"]["ms_per_step"]
    paper = results["env, image paper 640x480 -> 128"]["ms_per_step"]
    aero_us = (results["physics.step(10) (aero, no pixels)"]["ms_per_step"]
               - results["bare mj_step x10 (no aero, no pixels)"]["ms_per_step"]) * 1000.0
    print()
    print(table(results))
    print()
    print(f"env cost / floor:   {direct:.3f} / {floor:.3f} ms = {direct / floor:.2f}x")
    print(f"paper cost / floor: {paper:.3f} / {floor:.3f} ms = {paper / floor:.2f}x")
    print(f"aero overhead: {aero_us:.0f} us per env step (10 substeps)")
    print(f"task {TASK}, fixed level-trim action {np.round(trim_action(), 4).tolist()}, resets counted in the time")
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    print(f"command: {command}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(command=command, machine=info, task=TASK, seconds=args.seconds, rounds=args.rounds,
                           action=trim_action().tolist(), results=results), f, indent=2)
        print(f"wrote {args.json}")
    return 0


def add_env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=1.5, help="seconds per configuration per round")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")


# name -> (help, add_arguments, run)
SUBCOMMANDS = {
    "env": ("environment steps/s against a bare MuJoCo floor", add_env_arguments, run_env),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mjland.bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, add_arguments, _) in SUBCOMMANDS.items():
        add_arguments(sub.add_parser(name, help=help_text))
    args = parser.parse_args(argv)
    return SUBCOMMANDS[args.command][2](args)


if __name__ == "__main__":
    sys.exit(main())
