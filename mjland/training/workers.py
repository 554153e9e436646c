"""Environment workers: the training env stepped in N processes, feeding one learner (`--num_envs N`).

Each worker is a `ServerProcess` (a fresh interpreter) with its own environment (and so its own
renderer) and, with `expert_labels`, its own autopilot: DAgger's labels are made where the state is.
The learner sends one action per worker, the workers step at once, and each returns its timestep
(image, state, reward, discount), the autopilot's label for the new state and, at an episode's end,
the outcome and the first timestep of its next episode (a worker resets as soon as an episode ends,
so every round steps every worker once).

The learner's side of a worker is a `Lane`: the episode in flight, the actor's frame stack and the
exploration noise of that worker. An episode is buffered in its lane and added to the replay whole
when it ends, so the ring holds each episode's frames in order, as `ImageReplay` needs.

**Reproducible and exactly resumable.** Worker i's env draws from a seed derived from the run seed and
i (`seeds`), its noise from another, so a run is the same for a given seed and N. Each episode records
the env's random state before its reset and the actions sent since: a checkpoint keeps these, and a
resume re-flies every unfinished episode from that state with those actions, which gives back the same
frames, labels, env and autopilot state (the simulation is deterministic), and so the same run.
"""

import dataclasses
import os
import pickle
import socket
import subprocess
import sys
import traceback
from multiprocessing.connection import Connection

import numpy as np

from mjland.agent.history import History
from mjland.weather import Weather


class WorkerError(RuntimeError):
    """A worker's environment raised, or its process died."""


def seeds(run_seed: int, index: int) -> tuple:
    """(env seed, noise seed) of worker `index`: two words of the run seed's sequence with that key."""
    env_seed, noise_seed = np.random.SeedSequence(run_seed, spawn_key=(index,)).generate_state(2)
    return int(env_seed), int(noise_seed)


@dataclasses.dataclass(frozen=True)
class WorkerSpec:
    """What a worker builds: `mjland.load(task, seed=seed, state=True, weather=weather, perturbation=..., look=look,
    sensors=sensors)`.

    Args:
      task: the task name.
      seed: the env's seed (`seeds`).
      weather: the `Weather` of its episodes.
      perturb: draw starts around the task's own (`mjland.tasks.PERTURBATION`).
      labels: also return the autopilot's command for every state.
      assumed_turbulence: the teacher's gust margin (`RunSettings.assumed_turbulence`).
      look: what its camera sees (`RunSettings.look`).
      sensors: also observe the onboard sensors (an actor that reads them).
    """
    task: str
    seed: int
    weather: Weather
    perturb: bool
    labels: bool
    assumed_turbulence: object = None
    look: str = None
    sensors: bool = False


@dataclasses.dataclass
class Start:
    """An episode's first timestep, its label, and the env's random state before the reset."""
    rng_state: dict
    timestep: object
    label: object


@dataclasses.dataclass
class Step:
    """One env step: the timestep, the label of its state (None at the end or without labels) and, when
    the episode ended, its outcome and the worker's next episode."""
    timestep: object
    label: object
    outcome: dict = None
    next_start: Start = None


class _Episodes:
    """The worker's side: its env and autopilot, flying the actions it is sent."""

    def __init__(self, spec: WorkerSpec):
        import mjland
        from mjland.autopilot import Autopilot
        from mjland.tasks import PERTURBATION
        self.env = mjland.load(spec.task, seed=spec.seed, state=True, weather=spec.weather,
                               perturbation=PERTURBATION if spec.perturb else None, look=spec.look,
                               sensors=spec.sensors)
        self.pilot = Autopilot(self.env, assumed_w20=spec.assumed_turbulence) if spec.labels else None

    def _label(self, timestep):
        return None if self.pilot is None or timestep.last() else self.pilot(timestep)

    def begin(self, rng_state=None) -> Start:
        """Resets (from `rng_state` when given, else from the env's own streams)."""
        if rng_state is not None:
            self.env.task.set_rng_state(rng_state)
        rng_state = self.env.task.rng_state()
        timestep = self.env.reset()
        return Start(rng_state, timestep, self._label(timestep))

    def step(self, action) -> Step:
        timestep = self.env.step(action)
        if not timestep.last():
            return Step(timestep, self._label(timestep))
        return Step(timestep, None, dict(self.env.task.outcome), self.begin())

    def refly(self, rng_state, actions) -> tuple:
        """An unfinished episode again: the reset from `rng_state`, then `actions`; (Start, [Step])."""
        start = self.begin(rng_state)
        steps = []
        for action in actions:
            steps.append(self.step(action))
            if steps[-1].outcome is not None:
                raise ValueError(f"the re-flown episode ended after {len(steps)} of its {len(actions)} actions: "
                                 "this machine's simulation differs from the one that saved it")
        return start, steps


def _send(connection, message) -> None:
    """Plain pickles: multiprocessing's own would pass tensors by shared memory, which needs a
    `multiprocessing` child."""
    connection.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))


def _receive(connection):
    return pickle.loads(connection.recv_bytes())


def _serve(connection, server_class, spec) -> None:
    """A server process: builds `server_class(spec)`, then answers (command, argument) messages with
    ("ok", reply) or ("error", traceback)."""
    try:
        server = server_class(spec)
        while True:
            command, argument = _receive(connection)
            if command == "close":
                break
            try:
                _send(connection, ("ok", getattr(server, command)(*argument)))
            except Exception:   # the learner raises it with the server's traceback
                _send(connection, ("error", traceback.format_exc()))
    except (EOFError, KeyboardInterrupt):   # the learner is gone or interrupted
        pass
    except Exception:   # building the server failed: the reply to the first command says why
        _send(connection, ("error", traceback.format_exc()))
    finally:
        connection.close()


def serve_socket() -> None:
    """The main of a `ServerProcess`: the socket's descriptor is its argument, (server class, spec) the
    first message."""
    connection = Connection(int(sys.argv[1]))
    try:
        server_class, spec = _receive(connection)
    except (EOFError, KeyboardInterrupt):
        return
    _serve(connection, server_class, spec)


class ServerProcess:
    """One process of a fresh interpreter serving the methods of `server_class(spec)` over a socket.

    A fresh interpreter (not `multiprocessing`'s spawn) never imports the caller's main module again,
    so a script that trains needs no `if __name__ == "__main__":` guard. It finds the packages the
    caller's `sys.path` finds.

    Args:
      server_class: built in the process from `spec` (both picklable).
      spec: its argument.
      name: what errors call the process (e.g. "env worker 0").
    """

    def __init__(self, server_class, spec, name: str):
        self.name = name
        ours, theirs = socket.socketpair()
        self._connection = Connection(ours.detach())
        child = theirs.detach()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-c", "from mjland.training.workers import serve_socket; serve_socket()",
                 str(child)], pass_fds=(child,),
                env=dict(os.environ, PYTHONPATH=os.pathsep.join(path for path in sys.path if path)))
        finally:
            os.close(child)
        _send(self._connection, (server_class, spec))

    def send(self, command: str, argument: tuple = ()) -> None:
        """Asks for `command(*argument)`; `receive` returns the reply."""
        _send(self._connection, (command, argument))

    def ready(self) -> bool:
        """Whether a reply is waiting (`receive` would not block)."""
        return self._connection.poll()

    def receive(self):
        """The next reply; WorkerError for an error or a dead process."""
        try:
            status, reply = _receive(self._connection)
        except (EOFError, ConnectionResetError):
            try:
                code = self._process.wait(1.0)
            except subprocess.TimeoutExpired:
                code = None
            raise WorkerError(f"{self.name} (PID {self._process.pid}) exited without replying "
                              f"(exit code {code})") from None
        if status == "error":
            raise WorkerError(f"{self.name} failed:\n{reply}")
        return reply

    def ask_to_close(self) -> None:
        try:
            _send(self._connection, ("close", ()))
        except (BrokenPipeError, OSError):
            pass

    def join(self) -> None:
        """Waits for the process to end after `ask_to_close` (a stuck one is terminated after a few seconds)."""
        try:
            self._process.wait(5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._connection.close()

    def close(self) -> None:
        """Stops the process."""
        self.ask_to_close()
        self.join()


class EnvWorkers:
    """N worker processes, each with its own environment.

    Args:
      specs: one `WorkerSpec` per worker.
    """

    def __init__(self, specs):
        self._servers = [ServerProcess(_Episodes, spec, f"env worker {index}") for index, spec in enumerate(specs)]

    def __len__(self):
        return len(self._servers)

    def _call_all(self, command: str, arguments) -> list:
        for server, argument in zip(self._servers, arguments):
            server.send(command, argument)
        return self.receive()

    def begin(self) -> list:
        """Every worker resets from its own streams; one `Start` each."""
        return self._call_all("begin", [()] * len(self))

    def refly(self, episodes) -> list:
        """Worker i re-flies `episodes[i]` = (rng_state, actions); one (Start, [Step]) each."""
        return self._call_all("refly", episodes)

    def send_actions(self, actions) -> None:
        """Worker i steps with `actions[i]`; `receive` collects the `Step`s."""
        for server, action in zip(self._servers, actions):
            server.send("step", (action,))

    def receive(self) -> list:
        """The replies of every worker, in worker order; WorkerError for an error or a dead worker."""
        return [server.receive() for server in self._servers]

    def close(self) -> None:
        """Stops every worker (a stuck one is terminated after a few seconds)."""
        for server in self._servers:
            server.ask_to_close()
        for server in self._servers:
            server.join()


class Episode:
    """One worker's episode on the learner's side, buffered until it ends.

    Args:
      start: the worker's `Start`.
    """

    def __init__(self, start: Start):
        self.start = start
        self.actions, self.timesteps, self.labels = [], [], []
        self.label = start.label    # the label of the latest state: it goes with the next action
        self.total = 0.0            # the return so far
        self.outcome = None

    def add(self, action, step: Step) -> None:
        self.actions.append(action)
        self.timesteps.append(step.timestep)
        self.labels.append(self.label)
        self.label, self.total, self.outcome = step.label, self.total + step.timestep.reward, step.outcome

    def into(self, replay, labelled: bool) -> None:
        """Adds the episode to `replay` as one contiguous episode, as the in-process loop adds it."""
        first = self.start.timestep.observation
        replay.add_first(first["image"], first["state"], first.get("sensors"))
        for action, timestep, label in zip(self.actions, self.timesteps, self.labels):
            observation = timestep.observation
            replay.add(action, timestep.reward, timestep.discount, observation["image"], observation["state"],
                       label=label if labelled else None, next_sensors=observation.get("sensors"))

    def resume_state(self) -> tuple:
        """What re-flies it: (the env's random state before its reset, the actions since)."""
        return self.start.rng_state, list(self.actions)


class Lane:
    """The learner's side of one worker: its episode in flight, the actor's history, the noise.

    Args:
      noise: the worker's `OrnsteinUhlenbeck` exploration noise.
      config: the agent's `Config` (what the actor reads: `History.of`).
    """

    def __init__(self, noise, config):
        self.noise, self.config = noise, config
        self.episode = self.observation = None   # the observation: the actor's (images, sensors)

    def _open(self, start: Start) -> None:
        self.episode, self.history = Episode(start), History.of(self.config)
        self.observation = self.history(start.timestep)

    def begin(self, start: Start) -> None:
        """A new episode; the noise starts it at its mean, as `Trainer._fly` does."""
        self._open(start)
        self.noise.reset()

    def record(self, action, step: Step):
        """Adds the step to the episode; returns the episode when it ended (the next one has begun)."""
        self.episode.add(action, step)
        if step.outcome is None:
            self.observation = self.history(step.timestep)
            return None
        finished = self.episode
        self.begin(step.next_start)
        return finished

    def resume(self, start: Start, actions, steps) -> None:
        """The unfinished episode as a checkpoint left it, from its re-flight (the noise is restored apart)."""
        self._open(start)
        for action, step in zip(actions, steps):
            self.record(action, step)

    def state(self) -> dict:
        rng_state, actions = self.episode.resume_state()
        return dict(rng_state=rng_state, actions=actions, noise=self.noise.state.copy(),
                    noise_rng=self.noise.rng.bit_generator.state)

    def set_noise_state(self, state: dict) -> None:
        self.noise.state = np.array(state["noise"])
        self.noise.rng.bit_generator.state = state["noise_rng"]
