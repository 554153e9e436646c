"""`python train.py --task land_case1` (or `python -m mjland.training`): flags to settings and a Config.

Every agent option of `mjland.agent.config.Config` is a flag of its own type that overrides the
preset (`--agent`, default `recipe`); run settings are the other flags. See docs/training.md.
"""

import dataclasses
import os
import sys

from absl import flags

import mjland
from mjland import cli
from mjland.agent.config import DEFAULT_PRESET, PRESETS, CHOICES, Config, from_saved, preset
from mjland.training import rundir
from mjland.training.settings import DEFAULT_STEPS, RunSettings, settings_from_record
from mjland.weather import parse_turbulence

DIVERGED_STATUS = 1


def define_flags(flag_values=flags.FLAGS) -> None:
    """Defines the command-line flags (once, in the script that runs `main`)."""
    define = dict(flag_values=flag_values)
    defaults = RunSettings()
    flags.DEFINE_enum("task", defaults.task, mjland.TASKS, "The task to learn.", **define)
    flags.DEFINE_enum("agent", DEFAULT_PRESET, list(PRESETS), "Agent preset (docs/training.md).", **define)
    task_steps = ", ".join(f"{task} {steps:,}" for task, steps in DEFAULT_STEPS.items())
    flags.DEFINE_integer("steps", None, "Environment steps to train for (whole episodes: the last may run past "
                         f"it). Default: the task's ({task_steps}).", lower_bound=1, **define)
    flags.DEFINE_integer("seed", defaults.seed, "Seed of everything: networks, noise, replay sampling, env draws.",
                         **define)
    flags.DEFINE_enum("device", defaults.device, ["auto", "cpu", "cuda"], "auto: CUDA when present.", **define)
    flags.DEFINE_integer("threads", defaults.threads, "torch CPU threads of the learner and of the validator (0: "
                         "the machine's, halved with --validation_process). A resume must use the same count to "
                         "stay exact.", lower_bound=0, **define)
    flags.DEFINE_string("logdir", None, "Run directory (default runs/<task>-<agent>-seed<seed>).", **define)
    flags.DEFINE_bool("resume", False, "Continue the run in --logdir from its last checkpoint.", **define)
    flags.DEFINE_integer("eval_every", defaults.eval_every, "Env steps between validations.", lower_bound=1, **define)
    flags.DEFINE_integer("eval_episodes", defaults.eval_episodes, "Episodes per validation.", lower_bound=1,
                         **define)
    flags.DEFINE_integer("checkpoint_every", defaults.checkpoint_every, "Env steps between checkpoints.",
                         lower_bound=1, **define)
    flags.DEFINE_bool("perturb", defaults.perturb, "Train on starts drawn around the task's own "
                      "(mjland.tasks.PERTURBATION); --noperturb trains on the fixed start.", **define)
    flags.DEFINE_float("wall_budget_s", None, "Also stop at the first episode end after this many seconds of "
                       "wall-clock (warm start included).", lower_bound=1e-3, **define)
    flags.DEFINE_integer("num_envs", defaults.num_envs, "Env worker processes flying the training episodes (1: the "
                         "env in the learner's process). A run is reproducible for a given N; a resume must use "
                         "the same N.", lower_bound=1, **define)
    flags.DEFINE_bool("validation_process", defaults.validation_process, "Fly the validations in a process of "
                      "their own while training goes on (the same validations; each process then takes half "
                      "the threads): for a GPU learner, or a CPU whose updates gain nothing from a second "
                      "thread (docs/speed.md).", **define)
    cli.define_weather_flags(fraction=True, flag_values=flag_values)
    flags.DEFINE_string("look", None, "What the camera sees in training and validation: random (a new sun, sky, "
                        "grass, runway and camera each episode) or a parameterised look such as gain=0.7 "
                        "(docs/looks.md); held-out looks are refused. Default: the scene as it is.", **define)
    flags.DEFINE_string("assumed_turbulence", None, "The autopilot teacher flies this level's gust margin (or W20 "
                        "in m/s) in every episode, calm or not. Default: each episode's own turbulence.", **define)
    flags.DEFINE_string("init_policy", None, "Start the actor (and its target) from this policy.pt's weights "
                        "(fine-tuning). Its network must match the agent's, except that --frame_stack may be "
                        "longer.", **define)
    flags.DEFINE_bool("resume_files", True, "Keep what --resume needs (checkpoint, replay and demonstration "
                      "files: most of the disk a run uses). --noresume_files keeps only the record, metrics and "
                      "policies.", **define)
    for field in dataclasses.fields(Config):   # every agent option is a flag overriding the preset
        help_text = f"Agent option (default: the preset's); {field.type.__name__}."
        kind = type(field.default)
        if kind is bool:
            flags.DEFINE_bool(field.name, None, help_text, **define)
        elif kind is int:
            flags.DEFINE_integer(field.name, None, help_text, **define)
        elif kind is float:
            flags.DEFINE_float(field.name, None, help_text, **define)
        elif kind is tuple:
            flags.DEFINE_list(field.name, None, help_text + " Comma-separated integers.", **define)
        else:
            flags.DEFINE_enum(field.name, None, CHOICES[field.name], help_text, **define)


def agent_overrides(values=flags.FLAGS) -> dict:
    """The agent options given on the command line (the preset's others stay)."""
    overrides = {}
    for field in dataclasses.fields(Config):
        value = values[field.name].value
        if value is None:
            continue
        if isinstance(field.default, tuple):
            try:
                value = tuple(int(v) for v in value)
            except ValueError:
                raise ValueError(f"--{field.name}: expected comma-separated integers, got {','.join(value)!r}") from None
        overrides[field.name] = value
    return overrides


def settings_from_flags(values=flags.FLAGS, base: RunSettings = None) -> RunSettings:
    """The run settings of the flags: a setting whose flag is left at its default keeps `base`'s (the
    defaults, or what a resumed run recorded).

    Args:
      values: the parsed flags.
      base: the settings the given flags change (default: `RunSettings` of the task, its steps the task's).
    """
    base = base or RunSettings(task=values.task)
    parsed = dict(task=values.task, agent=values.agent, steps=values.steps, seed=values.seed, device=values.device,
                  threads=values.threads, eval_every=values.eval_every, eval_episodes=values.eval_episodes,
                  checkpoint_every=values.checkpoint_every,
                  assumed_turbulence=parse_turbulence(values.assumed_turbulence),
                  wall_budget_s=values.wall_budget_s, perturb=values.perturb, init_policy=values.init_policy,
                  resume_files=values.resume_files, num_envs=values.num_envs, look=values.look,
                  validation_process=values.validation_process)
    given = {name: value for name, value in parsed.items() if not values[name].using_default_value}
    return dataclasses.replace(base, weather=cli.weather_from_flags(values, base.weather), **given)


def resumed_run(values, logdir: str) -> tuple:
    """(settings, agent config) of `--resume`: the run's recorded ones, with the flags given now in place
    of theirs (`trainer.check_resume` then refuses a change that a resume may not make)."""
    run = rundir.RunDirectory(logdir)
    record = run.read_flags()   # refuses a directory without a resumable run, naming it
    try:
        settings = settings_from_flags(values, settings_from_record(record["settings"]))
        config = dataclasses.replace(from_saved(record["config"]), **agent_overrides(values))
    except ValueError as error:
        raise ValueError(f"{run.file(rundir.FLAGS)}: {error}") from None
    return settings, config


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    values = flags.FLAGS
    logdir = values.logdir or os.path.join("runs", f"{values.task}-{values.agent}-seed{values.seed}")
    if values.resume:
        settings, config = resumed_run(values, logdir)
    else:
        settings, config = settings_from_flags(values), preset(values.agent, **agent_overrides(values))
    if settings.init_policy and not values.resume and not os.path.isfile(settings.init_policy):
        raise FileNotFoundError(f"--init_policy {settings.init_policy}: no such file")   # before torch loads
    from mjland.training.trainer import TrainingDiverged, result_summary, train   # torch: after the flags
    try:
        trainer = train(settings, config, logdir, values.resume)
    except TrainingDiverged as error:
        sys.stderr.write(f"\nTraining stopped: {error}\n")
        return DIVERGED_STATUS
    print(result_summary(trainer))
    return 0


def run() -> None:
    define_flags()
    cli.run(main)
