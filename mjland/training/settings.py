"""What a run does besides the agent's hyperparameters (`RunSettings`), without torch: the command
line checks its flags before the learner's imports."""

import dataclasses
import math

import mjland
from mjland.sim import looks
from mjland.weather import CALM, Weather


def cuda_available() -> bool:
    import torch   # only for a device check: a flag error should not wait for torch
    return torch.cuda.is_available()


# The recipe's length per task (docs/results.md): a random start asks more than a perturbed one, and
# land_random's seeds landed more of the report's starts at 400k than at 160k, inside its 3 hours.
DEFAULT_STEPS = dict(land_case1=160_000, land_case2=160_000, land_case3=160_000, land_random=400_000)


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """What a run does besides the agent's hyperparameters.

    Args:
      task: a task name (`mjland.TASKS`).
      agent: the preset the agent config came from (recorded; `train` takes the config itself).
      steps: env steps to train for (whole episodes: the last may run past it); None: the task's
        `DEFAULT_STEPS`.
      seed: seeds the networks, noise, replay sampling and the training env's draws.
      device: auto (CUDA when present), cpu or cuda.
      threads: torch's CPU threads of the learner and of the validator (0: the machine's, halved with
        `validation_process`, at least one).
      eval_every, eval_episodes: env steps between validations, and their episodes.
      checkpoint_every: env steps between checkpoints.
      weather: the `Weather` of training and validation episodes.
      assumed_turbulence: the gust margin the autopilot teacher flies in every episode (a level or W20
        in m/s); None: each episode's own turbulence.
      wall_budget_s: also stop at the first episode end after this many seconds (warm start included).
      perturb: train on starts drawn around the task's own (`mjland.tasks.PERTURBATION`).
      init_policy: start the actor from this policy.pt (fine-tuning).
      resume_files: keep what `--resume` needs (checkpoint, replay, demonstrations); without them the
        directory holds only the record, the metrics and the policies.
      num_envs: env worker processes flying the training episodes (1: the env in the learner's process).
      look: what the camera sees in training and validation episodes (`mjland.load`'s look): None, the
        scene as it is; 'random', a new `mjland.sim.looks.TRAINING` draw each episode (validation's from
        its own fixed seed); or a parameterised look such as 'gain=0.7'. Held-out looks are refused: they
        are for testing what training never saw.
      validation_process: fly the validations in a process of their own while training goes on (the
        same validations; `mjland.training.validation`), instead of in the learner's process between
        episodes: for a GPU learner, or a CPU whose updates gain nothing from a second thread
        (`python -m mjland.bench train --threads 1,2`).
    """
    task: str = "land_case1"
    agent: str = "recipe"
    steps: int = None
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    eval_every: int = 5_000
    eval_episodes: int = 30
    checkpoint_every: int = 5_000
    weather: Weather = CALM
    assumed_turbulence: object = None
    wall_budget_s: float = None
    perturb: bool = True
    init_policy: str = None
    resume_files: bool = True
    num_envs: int = 1
    look: str = None
    validation_process: bool = False

    def __post_init__(self):
        if self.task not in mjland.TASKS:
            raise ValueError(f"Unknown task {self.task!r}; valid tasks: {', '.join(mjland.TASKS)}")
        if self.steps is None:
            object.__setattr__(self, "steps", DEFAULT_STEPS[self.task])
        for name in ("steps", "eval_every", "eval_episodes", "checkpoint_every", "num_envs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 0:
            raise ValueError(f"threads must be an integer >= 0 (0: torch's default), got {self.threads!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.device == "cuda" and not cuda_available():
            raise ValueError("device cuda: this torch build sees no CUDA device (use --device cpu or auto)")
        if self.wall_budget_s is not None and not (isinstance(self.wall_budget_s, (int, float))
                                                   and math.isfinite(self.wall_budget_s) and self.wall_budget_s > 0):
            raise ValueError(f"wall_budget_s must be a positive number of seconds, got {self.wall_budget_s!r}")
        if not isinstance(self.weather, Weather):
            raise ValueError(f"weather must be a mjland.Weather, got {self.weather!r}")
        if self.look is not None:
            check_training_look(self.look)
        if self.assumed_turbulence is not None:
            Weather(turbulence=self.assumed_turbulence)   # refuses a bad level with the valid ones

    @property
    def resolved_device(self) -> str:
        return ("cuda" if cuda_available() else "cpu") if self.device == "auto" else self.device


def settings_from_record(record: dict) -> RunSettings:
    """The `RunSettings` a run's flags.json holds under "settings" (a setting added to mjland since the
    run was written takes its default), or ValueError naming what this mjland does not know."""
    if not isinstance(record, dict):
        raise ValueError(f"recorded settings must be an object, got {type(record).__name__}")
    unknown = sorted(set(record) - {field.name for field in dataclasses.fields(RunSettings)})
    if unknown:
        raise ValueError(f"recorded settings unknown to this mjland: {', '.join(unknown)}")
    values = dict(record)
    if "weather" in values:
        try:
            values["weather"] = Weather(**values["weather"])
        except TypeError as error:
            raise ValueError(f"recorded weather {values['weather']!r} does not fit mjland.Weather: {error}") from None
    return RunSettings(**values)


def check_training_look(look) -> None:
    """Refuses a look that is not a name training may fly: a held-out look, or one `looks` cannot read."""
    if not isinstance(look, str):
        raise ValueError(f"look must be a name such as 'random' or 'gain=0.7', got {look!r}")
    if look in looks.HELD_OUT:
        raise ValueError(f"look {look!r} is held out: no training run flies it (train with 'random'; held-out "
                         f"looks: {', '.join(looks.HELD_OUT)})")
    looks.resolve(look)   # an unknown name or a bad parameter: ValueError naming it
