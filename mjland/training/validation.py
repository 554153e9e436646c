"""A run's validations: the fixed validation starts, the rule that picks the run's policy, and a
process of their own that flies them beside training (`RunSettings.validation_process`).

Every validation flies the actor noise-free from the same starts: seed `VALIDATION_SEED` (never a
training seed the defaults use, nor the report's seed 100), perturbed around the case's own start in
the paper cases, random in `land_random`, in the run's weather and looks.

**In a process of its own** the learner sends a copy of the deployed actor's weights and trains on
while the validator flies them; the result comes back a few episodes later and is logged at the env
step, update count and wall-clock of the copy, as an in-process validation would be. Either way the
copy flies on the CPU with the run's torch thread count, so the two give the same validations, to the
bit (tested). The learner's updates do not parallelise over a second thread on a small CPU
(docs/speed.md), so the validator's core is otherwise idle time of the run. A checkpoint keeps the
validations in flight (`in_flight`), which a resumed run flies again.
"""

import dataclasses
import math

import torch

import mjland
from mjland.agent.config import Config
from mjland.agent.ddpg import DDPG
from mjland.agent.history import History
from mjland.evaluate import fly, summarise
from mjland.tasks import PERTURBATION, STATE_SIZE
from mjland.training.workers import ServerProcess
from mjland.weather import Weather

VALIDATION_SEED = 10_000


def validation_env(task: str, weather: Weather, look, sensors: bool):
    """The env of a run's validations: the same starts (and looks) every time."""
    return mjland.load(task, seed=VALIDATION_SEED, weather=weather,
                       perturbation=None if task == "land_random" else PERTURBATION, look=look, sensors=sensors)


def validate(env, agent, episodes: int) -> dict:
    """Noise-free episodes from the validation starts (`env` reseeded first): mean return, success
    rates and mean touchdown metrics, as logged scalars."""
    env.task.reseed(VALIDATION_SEED)
    history = History.of(agent.config)

    def policy(timestep):
        images, sensors = history(timestep)
        return agent.act(images, explore=False, sensors=sensors)
    results = [fly(env, policy) for _ in range(episodes)]
    summary = summarise([outcome for outcome, _ in results], [total for _, total in results])
    scalars = {"eval/return": summary["return_mean"], "eval/success_rate": summary["success_rate"],
               "eval/paper_criterion_rate": summary["paper_criterion_rate"]}
    for key in ("final_height", "lateral_error", "heading_error_deg", "sink_rate", "touchdown_x"):
        scalars[f"eval/{key}"] = summary[key]["mean"] if summary[key] else None
    return scalars


def selection_score(scalars: dict) -> tuple:
    """The rule that picks a run's policy: most landings, then the smallest mean lateral error at
    touchdown (none counts as the worst), then the highest return."""
    lateral = scalars["eval/lateral_error"]
    return (scalars["eval/success_rate"], -math.inf if lateral is None else -lateral, scalars["eval/return"])


@dataclasses.dataclass(frozen=True)
class ValidatorSpec:
    """What the validator builds and how it flies.

    Args:
      task, weather, look: the run's (`validation_env`).
      config: the agent's `Config` (the actor's network and what it reads).
      episodes: episodes per validation.
      threads: torch's CPU threads in the validator (the learner's count).
    """
    task: str
    weather: Weather
    look: object
    config: Config
    episodes: int
    threads: int


class Validator:
    """A validation env and an agent whose deployed actor takes the weights it is sent (on the CPU).

    Args:
      spec: the `ValidatorSpec`. Building the agent seeds torch's global generator: build a validator
        before the learner's agent, or in a process of its own.
    """

    def __init__(self, spec: ValidatorSpec):
        if spec.threads:
            torch.set_num_threads(spec.threads)
        self.env = validation_env(spec.task, spec.weather, spec.look, spec.config.actor_sensors)
        self.agent = DDPG(spec.config, self.env.action_spec(), STATE_SIZE, device="cpu", seed=0)
        self.episodes = spec.episodes

    def validate(self, actor: dict) -> dict:
        """The scalars of `validate` for the actor of weights `actor`."""
        self.agent.set_actor_weights(actor)
        return validate(self.env, self.agent, self.episodes)


@dataclasses.dataclass
class Validation:
    """A validation of the actor as it was at `step` (after `updates`, `wall` seconds into the run):
    its weights and, once flown, its scalars."""
    step: int
    updates: int
    wall: float
    actor: dict
    scalars: dict = None


class InProcessValidations:
    """Validations flown in the learner's process as they are sent (`validation_process` off).

    Args:
      spec: the `ValidatorSpec`.
      pause: a context manager factory (the progress line's pause) held while a validation flies.
    """

    def __init__(self, spec: ValidatorSpec, pause):
        self.validator = Validator(spec)
        self._pause = pause
        self._done = []

    def send(self, sent: Validation) -> None:
        with self._pause():
            sent.scalars = self.validator.validate(sent.actor)
        self._done.append(sent)

    def collect(self, wait: bool = False) -> list:
        """The validations flown since the last collect, in the order sent."""
        done, self._done = self._done, []
        return done

    def in_flight(self) -> list:
        """None: each is flown as it is sent."""
        return []

    def close(self) -> None:
        pass


class ValidationProcess:
    """The validator in a process of its own and the validations sent to it, answered in the order sent.

    Args:
      spec: the `ValidatorSpec` (the process builds its env while the learner's warm start runs).
    """

    def __init__(self, spec: ValidatorSpec):
        self._server = ServerProcess(Validator, spec, "validator")
        self._in_flight = []

    def send(self, sent: Validation) -> None:
        self._server.send("validate", (sent.actor,))
        self._in_flight.append(sent)

    def collect(self, wait: bool = False) -> list:
        """The validations flown so far, in the order sent (every one sent, with `wait`); WorkerError
        when the validator failed or died."""
        done = []
        while self._in_flight and (wait or self._server.ready()):
            sent = self._in_flight.pop(0)
            sent.scalars = self._server.receive()
            done.append(sent)
        return done

    def in_flight(self) -> list:
        """The validations sent and not yet collected, in the order sent."""
        return list(self._in_flight)

    def close(self) -> None:
        self._server.close()
