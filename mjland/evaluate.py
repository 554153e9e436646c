"""Noise-free, seeded evaluation of a policy: one JSON line per episode and a summary table (with,
for the episodes that did not land, each landing limit their touchdowns exceeded or how they ended).

    python -m mjland.evaluate --task land_case1 --policy policies/land_case1.pt --episodes 10 --seed 0
    python -m mjland.evaluate --task land_random --policy autopilot --episodes 50 --turbulence light --json out.json
    python -m mjland.evaluate --task land_random --policy autopilot --episodes 100 --wind 0,3,0
    python -m mjland.evaluate --task land_case1 --policy policies/land_case1.pt --episodes 100 --perturb

`--perturb` draws every start around the task's own (`mjland.tasks.PERTURBATION`: +-3 m in x, +-2 m in
y, +-1 m in z, +-5 deg of heading, +-1 m/s of speed).

`--turbulence_axes w` (any subset of uvw) keeps only those gust components of `--turbulence`, from the
same noise draws as the full turbulence of that seed: `--turbulence moderate --turbulence_axes w` flies
its vertical gusts alone.

`--look dusk` flies every episode in a held-out look of `mjland.sim.looks` (`--look random`: a training
draw each episode; `--look gain=0.7,noise_sigma=8`: changes of the default look).

`--policy` is a policy.pt path, `autopilot`, `zero` (all commands 0) or `random` (uniform, seeded).
"""

import collections
import dataclasses
import json

import numpy as np
from absl import flags

from mjland import cli
from mjland.files import atomic_write_json, check_writable_file
from mjland.weather import CALM


def fly(env, policy):
    """Flies one episode; returns (outcome dict, episode return)."""
    timestep = env.reset()
    total = 0.0
    while not timestep.last():
        timestep = env.step(policy(timestep))
        total += timestep.reward
    return env.task.outcome, total


def evaluate_policy(task: str, policy_spec: str, episodes: int, seed: int = 0, weather=CALM,
                    perturb: bool = False, on_episode=None, look=None) -> dict:
    """Flies `episodes` seeded, noise-free episodes; returns the outcomes, returns and their summary.

    Args:
      task: a task name; policy_spec: as `mjland.load_policy`; seed: start draws, turbulence and looks.
      weather: the `mjland.Weather` flown.
      perturb: draw each start around the task's own (`mjland.tasks.PERTURBATION`).
      look: what the camera sees, as `mjland.tasks.Landing`'s look (None: the scene as it is).
      on_episode: called with (outcome, return) after each episode.
    """
    import mjland
    from mjland.policies import observations
    from mjland.tasks import PERTURBATION
    autopilot = policy_spec == "autopilot"   # flies on the state alone: no image to render
    env = mjland.load(task, seed=seed, image_pipeline=None if autopilot else "direct", weather=weather,
                      perturbation=PERTURBATION if perturb else None, look=look, **observations(policy_spec))
    policy = mjland.load_policy(policy_spec, env, seed=seed)
    outcomes, returns = [], []
    for _ in range(episodes):
        outcome, total = fly(env, policy)
        outcomes.append(outcome)
        returns.append(total)
        if on_episode:
            on_episode(outcome, total)
    return dict(episodes=outcomes, returns=returns, summary=summarise(outcomes, returns))


def summarise(outcomes, returns) -> dict:
    """Success rates, the paper's two metrics (mean and worst) and the other touchdown numbers."""
    def stats(key):
        values = [o[key] for o in outcomes if o[key] is not None]
        return dict(mean=float(np.mean(values)), worst=float(np.max(np.abs(values)))) if values else None
    n = len(outcomes)
    # The paper's criterion: final height < 0.2 m and lateral error < 0.5 m at touchdown.
    paper = sum(o["lateral_error"] is not None and o["final_height"] < 0.2 and o["lateral_error"] < 0.5
                for o in outcomes)
    ended = collections.Counter(o["terminated_by"] for o in outcomes)
    # Why the others did not land: each landing limit a touchdown exceeded, or how the flight ended.
    missed = collections.Counter()
    for o in outcomes:
        if not o["landed"]:
            missed.update(o["missed_limits"] or [o["terminated_by"]])
    return dict(episodes=n, success_rate=sum(o["landed"] for o in outcomes) / n, paper_criterion_rate=paper / n,
                final_height=stats("final_height"), lateral_error=stats("lateral_error"),
                heading_error_deg=stats("heading_error_deg"), sink_rate=stats("sink_rate"),
                touchdown_x=stats("touchdown_x"), return_mean=float(np.mean(returns)),
                terminated_by={k: v / n for k, v in sorted(ended.items())},
                missed={k: v / n for k, v in missed.most_common()})


def table(summary: dict) -> str:
    """The summary as a small markdown table."""
    rows = [("episodes", summary["episodes"]), ("landed", f"{summary['success_rate']:.0%}"),
            ("paper criterion (final height < 0.2 m, lateral < 0.5 m)", f"{summary['paper_criterion_rate']:.0%}")]
    for key, unit in (("final_height", "m"), ("lateral_error", "m"), ("heading_error_deg", "deg"),
                      ("sink_rate", "m/s"), ("touchdown_x", "m")):
        s = summary[key]
        rows.append((f"{key} ({unit}) mean / worst", "-" if s is None else f"{s['mean']:.3f} / {s['worst']:.3f}"))
    rows.append(("return (mean)", f"{summary['return_mean']:.1f}"))
    rows += [(f"terminated_by {k}", f"{v:.0%}") for k, v in summary["terminated_by"].items()]
    rows += [(f"not landed: {k}", f"{v:.0%}") for k, v in summary["missed"].items()]
    return "\n".join(["| metric | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows])


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    options = flags.FLAGS
    weather = cli.weather_from_flags()
    if options.json:
        check_writable_file(options.json, "--json")
    result = evaluate_policy(options.task, options.policy, options.episodes, options.seed, weather, options.perturb,
                             on_episode=lambda outcome, total: print(json.dumps(dict(outcome, episode_return=total))),
                             look=options.look)
    print(table(result["summary"]))
    if options.json:
        atomic_write_json(dict(task=options.task, policy=options.policy, seed=options.seed,
                               weather=dataclasses.asdict(weather), perturb=options.perturb, look=options.look,
                               **result), options.json)


if __name__ == "__main__":
    flags.DEFINE_string("task", "land_case1", "Task name.")
    flags.DEFINE_string("policy", "autopilot", "policy.pt path, autopilot, zero or random.")
    flags.DEFINE_integer("episodes", 10, "Episodes to fly.", lower_bound=1)
    flags.DEFINE_integer("seed", 0, "Seed of the start draws, turbulence and the random policy.")
    cli.define_weather_flags()
    flags.DEFINE_string("look", None, "What the camera sees: random, default, a held-out look (dusk, overcast, "
                        "noon_glare, concrete, worn_paint, low_light_noisy) or field=value[,...] changes of the "
                        "default (see mjland.sim.looks).")
    flags.DEFINE_bool("perturb", False, "Draw every start around the task's own (see the module docstring).")
    flags.DEFINE_string("json", None, "Also write every outcome and the summary to this file.")
    cli.run(main)
