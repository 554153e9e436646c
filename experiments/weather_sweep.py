"""Landed rate against the weather: Dryden intensity (W20) and steady crosswind, per policy.

    python -m experiments.weather_sweep --policy autopilot --policy policies/land_random.pt \
        --episodes 100 --policy_episodes 30 --seed 100 --out docs/weather_sweep

Flies every policy on the same seeded starts (and gust streams) of `--task` under each condition:

* turbulence: Dryden (MIL-F-8785C, all three gust components) at W20 = 0, 5, 10, 15, 20 and 30 kt
  (15 kt is `light`, 30 kt `moderate`), no steady wind; printed with sigma_u / V, the Dryden sigma_u
  at 10 ft (its low-altitude floor) over the autopilot's approach airspeed;
* crosswind: steady wind across the runway from -5 to 5 m/s (world +y, the velocity of the air:
  > 0 blows from the right of an aircraft landing along +x), no turbulence;
* direction: a steady 3 m/s wind blowing towards each of 8 directions, every 45 deg (0: along +x,
  a tailwind; 90: towards +y, from the right; 180: a headwind), no turbulence.

`--sweeps` picks among them. A condition met in two sweeps (calm air; the 3 m/s crosswinds) is flown
once. The episodes come from `mjland.evaluate.evaluate_policy` (which flies `fly` and tallies
`summarise`). Writes `<out>.md` (the tables), `<out>.json` (each condition's summary) and
`<out>.png` (landed rate against W20 and against the crosswind), again after every condition, and
nothing else.

`--reuse FILE` keeps the rows of an earlier sweep's JSON (the same task and seed) whose policy,
condition and episodes match instead of flying them again: `--reuse <out>.json` continues a sweep that
was stopped, and the JSON of another sweep adds its policies' rows to this one's table and plot.
"""

import math

from absl import flags

import mjland
from mjland import cli
from mjland.autopilot import Autopilot
from mjland.evaluate import evaluate_policy
from mjland.files import atomic_write, atomic_write_json, check_writable_file, read_json
from mjland.sim import turbulence

W20_KT = (0, 5, 10, 15, 20, 30)
CROSSWIND = (-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0)   # m/s, world +y
DIRECTIONS_DEG, DIRECTION_SPEED = (0, 45, 90, 135, 180, 225, 270, 315), 3.0   # deg from +x towards +y; m/s
SWEEPS = ("turbulence", "crosswind", "direction")

flags.DEFINE_multi_string("policy", ["autopilot"], "Policies to fly (as mjland.load_policy); repeat the flag.")
flags.DEFINE_string("task", "land_random", "Task name.")
flags.DEFINE_integer("episodes", 100, "Episodes per condition.", lower_bound=1)
flags.DEFINE_integer("policy_episodes", None, "Episodes per condition for the policy.pt policies (image "
                     "rendering makes them slower); default --episodes.", lower_bound=1)
flags.DEFINE_integer("seed", 100, "Seed of the start draws and the turbulence.")
flags.DEFINE_list("sweeps", list(SWEEPS), f"Sweeps to fly, any of {', '.join(SWEEPS)}.")
flags.DEFINE_string("out", "docs/weather_sweep", "Output path without extension: writes .md, .json and .png.")
flags.DEFINE_multi_string("reuse", [], "An earlier sweep's .json (same task and seed) whose rows of these policies "
                          "and episodes are kept, not flown again; repeat the flag. Its other rows are left out.")
FLAGS = flags.FLAGS


def sigma_u_over_airspeed(w20_kt: float, airspeed: float = Autopilot.APPROACH_SPEED) -> float:
    """The Dryden sigma_u at 10 ft of W20 `w20_kt` (knots) over `airspeed` (m/s)."""
    return turbulence.dryden_parameters(0.0, w20_kt * turbulence.KT)[0] / airspeed


def direction_wind(degrees: float) -> tuple:
    """The DIRECTION_SPEED wind (world m/s) blowing towards `degrees` (from +x towards +y)."""
    return tuple(round(DIRECTION_SPEED * v, 9) + 0.0
                 for v in (math.cos(math.radians(degrees)), math.sin(math.radians(degrees)), 0.0))


def conditions(sweeps=SWEEPS):
    """(sweep, level, Weather) of every condition of `sweeps`, in their order."""
    unknown = set(sweeps) - set(SWEEPS)
    if unknown or not sweeps:
        raise ValueError(f"--sweeps must name some of {', '.join(SWEEPS)}, got {', '.join(sweeps) or 'none'}")
    levels = dict(turbulence=[(kt, mjland.Weather(turbulence=kt * turbulence.KT if kt else None)) for kt in W20_KT],
                  crosswind=[(v, mjland.Weather(wind=(0.0, v, 0.0))) for v in CROSSWIND],
                  direction=[(d, mjland.Weather(wind=direction_wind(d))) for d in DIRECTIONS_DEG])
    for kind in sweeps:
        for level, weather in levels[kind]:
            yield kind, level, weather


OUTCOME = ("episodes", "landed", "success_rate", "missed", "lateral_error", "sink_rate", "heading_error_deg")


def sweep(task: str, policies, episodes: int, policy_episodes: int, seed: int, sweeps=SWEEPS,
          on_row=None, earlier=()) -> list:
    """Flies every policy under every condition; returns one row per (policy, condition).

    Args:
      task: a task name; policies: `mjland.load_policy` specs; seed: start draws and turbulence.
      episodes: episodes per condition; policy_episodes: the same for policy.pt files.
      sweeps: which of SWEEPS to fly.
      on_row: called with the rows so far after each condition.
      earlier: rows of an earlier sweep of the same task and seed; a condition whose row for the same
        policy and episodes is among them is taken from it, not flown.
    """
    earlier = {(r["policy"], r["sweep"], r["level"], r["episodes"]): r for r in earlier}
    rows = []
    for policy in policies:
        n = policy_episodes if policy.endswith(".pt") else episodes
        outcomes = {}   # Weather -> OUTCOME fields: a condition two sweeps share is flown once
        for kind, level, weather in conditions(sweeps):
            reused = earlier.get((policy, kind, level, n))
            if reused is not None:   # its outcome also stands for the conditions that share its weather
                outcome = {k: reused[k] for k in OUTCOME}
                outcomes.setdefault(weather, outcome)
            else:
                if weather not in outcomes:
                    summary = evaluate_policy(task, policy, n, seed, weather)["summary"]
                    outcomes[weather] = dict(episodes=n, landed=round(summary["success_rate"] * n),
                                             **{k: summary[k] for k in OUTCOME[2:]})
                outcome = outcomes[weather]
            row = dict(policy=policy, sweep=kind, level=level, **outcome)
            if kind == "turbulence":
                row["sigma_u_over_v"] = sigma_u_over_airspeed(level)
            rows.append(row)
            print(f"{policy} {kind} {level:g}: landed {row['landed']}/{n}"
                  + (f" (sigma_u/V {row['sigma_u_over_v']:.2f})" if kind == "turbulence" else "")
                  + (" (reused)" if reused is not None else ""), flush=True)
            if on_row:
                on_row(rows)
    return rows


def earlier_rows(paths, task: str, seed: int) -> list:
    """The rows of the sweep JSON files `paths`, refused (ValueError naming the file) when one is not a
    sweep's or flew another task or seed."""
    rows = []
    for path in paths:
        earlier = read_json(path, "weather sweep JSON")
        if not isinstance(earlier.get("rows"), list):
            raise ValueError(f"--reuse {path}: not a weather sweep's JSON (it has no rows)")
        if (earlier.get("task"), earlier.get("seed")) != (task, seed):
            raise ValueError(f"--reuse {path}: flew task {earlier.get('task')!r} with seed {earlier.get('seed')!r}, "
                             f"not {task!r} with seed {seed}")
        for number, row in enumerate(earlier["rows"]):
            missing = [k for k in ("policy", "sweep", "level") + OUTCOME if not isinstance(row, dict) or k not in row]
            if missing:
                raise ValueError(f"--reuse {path}: row {number} is not a sweep row (it lacks {', '.join(missing)})")
        rows += earlier["rows"]
    return rows


def markdown(rows, task: str, seed: int) -> str:
    """The two tables (landed of flown, per policy) of the sweep's rows."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cell = {(r["policy"], r["sweep"], r["level"]): f"{r['landed']}/{r['episodes']}" for r in rows}
    head = "| " + " | ".join(f"`{p}`" for p in policies) + " |"
    rule = "|---" * len(policies) + "|"
    lines = [f"Landed of flown, `{task}` starts of seed {seed} (`python -m experiments.weather_sweep`).", "",
             "Dryden turbulence (all three components), no steady wind:", "",
             "| W20 (kt) | W20 (m/s) | sigma_u / V " + head, "|---|---|---" + rule]
    for kt in W20_KT:
        lines.append(f"| {kt} | {kt * turbulence.KT:.2f} | {sigma_u_over_airspeed(kt):.2f} | "
                     + " | ".join(cell.get((p, "turbulence", kt), "-") for p in policies) + " |")
    lines += ["", "Steady crosswind (world +y, m/s; > 0 from the right), no turbulence:", "",
              "| crosswind (m/s) " + head, "|---" + rule]
    for crosswind in CROSSWIND:
        lines.append(f"| {crosswind:+g} | " + " | ".join(cell.get((p, "crosswind", crosswind), "-")
                                                        for p in policies) + " |")
    lines += ["", f"Steady {DIRECTION_SPEED:g} m/s wind blowing towards each direction (deg from +x towards +y: "
              "0 tailwind, 90 from the right, 180 headwind), no turbulence:", "",
              "| towards (deg) | wind (m/s) " + head, "|---|---" + rule]
    for degrees in DIRECTIONS_DEG:
        wind = ", ".join(f"{v:.2f}" for v in direction_wind(degrees)[:2])
        lines.append(f"| {degrees} | ({wind}) | " + " | ".join(cell.get((p, "direction", degrees), "-")
                                                              for p in policies) + " |")
    return "\n".join(lines) + "\n"


def plot(rows, path: str) -> None:
    """Landed rate against W20 and against the crosswind, one line per policy, to a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for policy in dict.fromkeys(r["policy"] for r in rows):
        for ax, kind in zip(axes, ("turbulence", "crosswind")):
            points = [(r["level"], 100 * r["success_rate"]) for r in rows
                      if r["policy"] == policy and r["sweep"] == kind]
            if points:
                ax.plot(*zip(*points), marker="o", label=policy)
    axes[0].set(xlabel="Dryden W20 (kt)", ylabel="landed (%)", ylim=(-2, 102), title="turbulence")
    axes[1].set(xlabel="steady crosswind (m/s, > 0 from the right)", title="crosswind")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    figure.tight_layout()
    with atomic_write(path) as f:
        figure.savefig(f, format="png", dpi=80)
    plt.close(figure)


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    for extension in ("md", "json", "png"):
        check_writable_file(f"{FLAGS.out}.{extension}", "--out")
    if FLAGS.task not in mjland.TASKS:
        raise ValueError(f"Unknown task {FLAGS.task!r}; valid tasks: {', '.join(mjland.TASKS)}")
    list(conditions(FLAGS.sweeps))   # refuses unknown sweeps before any flight
    earlier = earlier_rows(FLAGS.reuse, FLAGS.task, FLAGS.seed)

    def write(rows):
        atomic_write_json(dict(task=FLAGS.task, seed=FLAGS.seed, sweeps=FLAGS.sweeps, w20_kt=list(W20_KT),
                               crosswind=list(CROSSWIND), directions_deg=list(DIRECTIONS_DEG),
                               direction_speed=DIRECTION_SPEED, approach_airspeed=Autopilot.APPROACH_SPEED,
                               rows=rows), f"{FLAGS.out}.json")
        with atomic_write(f"{FLAGS.out}.md", "w") as f:
            f.write(markdown(rows, FLAGS.task, FLAGS.seed))
        plot(rows, f"{FLAGS.out}.png")

    rows = sweep(FLAGS.task, FLAGS.policy, FLAGS.episodes, FLAGS.policy_episodes or FLAGS.episodes, FLAGS.seed,
                 FLAGS.sweeps, on_row=write, earlier=earlier)
    print(markdown(rows, FLAGS.task, FLAGS.seed))


if __name__ == "__main__":
    cli.run(main)
