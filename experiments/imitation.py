"""The imitation gap: how much of the autopilot's commands an observation can explain.

DAgger trains the image-only actor towards the autopilot's command (its label) at every state the actor
visits. Part of a label may follow from what the camera cannot show: one frame shows where the
aircraft is and how it is oriented, not how fast it moves. This tool measures that on a `dagger` run's
replay, which holds each frame's label and privileged flight state (mjland.tasks.STATE_LAYOUT):

* for subsets of the flight state, a small MLP is fitted from the subset to the labels; its held-out
  explained variance bounds what an observation carrying only that subset can imitate (position and
  attitude: what one frame shows);
* the same with a history (`--frame_stack k --history_stride s`, the `sensors` preset's 4 and 3): the
  subset at the frame and the k - 1 frames s steps before it in its episode, the span an actor with that
  history sees; and, where the replay stores the onboard sensors' readings (a `sensors` run), the
  one-frame subset with the history of readings, which bounds what such an actor can imitate;
* a trained actor's (`--policy`) explained variance on the same held-out frames.

    python -m experiments.imitation --replay runs/land_random-dagger-bc40-sigma03-seed7/replay-456125.npz \\
        --policy policies/land_random.pt

Commands are compared in normalised units (each scaled to [-1, 1] by the action spec's range, as the
cloning loss does). The held-out transitions are the replay's latest HELD_OUT_FRACTION of episodes,
whole: the fits never see them, and they are flown by the run's latest actor, the states that matter
now. An actor of the same run saved after they were flown has trained on them: score actors saved
before (the run's checkpoints at an earlier step) or from other runs.
"""

import numpy as np
import torch
from absl import app, flags
from torch.nn import functional as F

from mjland.agent.networks import mlp
from mjland.agent.policy import load_actor
from mjland.agent.buffer import ImageReplay
from mjland.sim.physics import SURFACES, LandingPhysics
from mjland.tasks import STATE_LAYOUT

COMMANDS = SURFACES + ("throttle",)   # the action's order (the scene's actuators)
HELD_OUT_FRACTION = 0.1
MIN_EPISODES = 10   # the held-out tenth is at least one whole episode
# What each row's MLP reads, by STATE_LAYOUT field.
ONE_FRAME = ("position", "attitude")   # what one camera frame shows
STATE_SUBSETS = {
    "position + attitude (one frame)": ONE_FRAME,
    "+ velocity": ("position", "attitude", "velocity"),
    "+ body rates": ("position", "attitude", "body_rates"),
    "full state": tuple(name for name, _ in STATE_LAYOUT),
}
FIT_HIDDEN, FIT_BATCH, FIT_LR = (256, 256), 256, 1e-3


def action_bounds():
    """(minimum, maximum) of the six commands: the scene's actuator ranges, as in every task's action spec."""
    ranges = LandingPhysics.from_scene().model.actuator_ctrlrange
    return ranges[:, 0].copy(), ranges[:, 1].copy()


def state_columns(fields) -> list:
    """Column indices of the named STATE_LAYOUT fields, in layout order."""
    unknown = set(fields) - {name for name, _ in STATE_LAYOUT}
    if unknown:
        raise ValueError(f"not STATE_LAYOUT fields: {sorted(unknown)}")
    columns, start = [], 0
    for name, width in STATE_LAYOUT:
        if name in fields:
            columns += range(start, start + width)
        start += width
    return columns


def normalise(commands, minimum, maximum) -> np.ndarray:
    """Commands (N, 6) in the action spec's units -> each scaled to [-1, 1] over its range."""
    minimum, maximum = np.asarray(minimum, np.float64), np.asarray(maximum, np.float64)
    return (np.asarray(commands, np.float64) - (maximum + minimum) / 2) / ((maximum - minimum) / 2)


def explained_variance(predicted, target) -> np.ndarray:
    """Per column, 1 - mean squared error / variance of the target; NaN where the target is constant."""
    predicted, target = np.asarray(predicted, np.float64), np.asarray(target, np.float64)
    variance = target.var(axis=0)
    error = ((predicted - target) ** 2).mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(variance > 1e-12, 1.0 - error / variance, np.nan)


def fit_state_model(inputs, targets, updates: int, seed: int = 0):
    """Fits an MLP from inputs (N, k) to targets (N, 6) by mean squared error; returns predict(inputs).

    Inputs are standardised with the training set's mean and spread.
    """
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    mean, spread = inputs.mean(axis=0), inputs.std(axis=0) + 1e-6
    x = torch.as_tensor((inputs - mean) / spread, dtype=torch.float32)
    y = torch.as_tensor(targets, dtype=torch.float32)
    net = mlp(x.shape[1], FIT_HIDDEN, y.shape[1])
    optimiser = torch.optim.Adam(net.parameters(), lr=FIT_LR)
    for _ in range(updates):
        batch = torch.randint(0, len(x), (FIT_BATCH,), generator=generator)
        loss = F.mse_loss(net(x[batch]), y[batch])
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    def predict(new_inputs):
        with torch.no_grad():
            return net(torch.as_tensor((new_inputs - mean) / spread, dtype=torch.float32)).numpy()
    return predict


def split(replay: ImageReplay):
    """(training, held-out) slot indices of the replay's labelled transitions: the held-out ones are the
    latest HELD_OUT_FRACTION of its episodes, whole, which no fit sees."""
    if not replay.label_dim or not replay.state_dim:
        raise ValueError("the replay holds no expert labels or no flight state: it must come from a run "
                         "with expert_labels (the `dagger` preset) and a state critic")
    slots = replay.valid_slots()
    episodes = replay.episode_numbers(slots)
    count = int(episodes.max()) + 1 if len(slots) else 0
    if count < MIN_EPISODES:
        raise ValueError(f"the replay holds {count} episode{'' if count == 1 else 's'}: holding out the latest "
                         f"{HELD_OUT_FRACTION:.0%} of them needs at least {MIN_EPISODES}")
    held = episodes >= count - round(HELD_OUT_FRACTION * count)
    return slots[~held], slots[held]


def actor_predictions(policy_path: str, replay: ImageReplay, slots, minimum, maximum,
                      batch: int = 512) -> np.ndarray:
    """The noise-free commands (N, 6) of a policy.pt's actor for the frames at `slots`."""
    actor, policy = load_actor(policy_path, minimum, maximum)
    config = policy["config"]
    if config.actor_sensors and not replay.sensor_dim:
        raise ValueError(f"{policy_path}: this actor reads the onboard sensors, but the replay holds none: "
                         "it must come from a run whose actor reads them")

    def commands(chunk):
        images, sensors = replay.observations(chunk, config.frame_stack, config.history_stride)
        inputs = [torch.as_tensor(images)] + ([torch.as_tensor(sensors)] if config.actor_sensors else [])
        return actor(*inputs).numpy()
    with torch.no_grad():
        return np.concatenate([commands(slots[i:i + batch]) for i in range(0, len(slots), batch)])


def imitation_gap(replay: ImageReplay, policies=(), updates: int = 6000, frame_stack: int = 1,
                  history_stride: int = 1) -> dict:
    """{row name: explained variance per command} for each state subset, each history of the one-frame
    subset (with the sensors' readings where the replay stores them) and each policy path.

    Args:
      replay: a labelled replay with the flight state (`split`).
      policies: policy.pt paths whose actors are scored.
      updates: training steps of each MLP.
      frame_stack, history_stride: the history of the history rows (frame_stack 1: no such rows).
    """
    minimum, maximum = action_bounds()
    train, held = split(replay)
    states, labels = replay.states(), normalise(replay.labels(), minimum, maximum)
    inputs = {name: lambda slots, columns=state_columns(fields): states[slots][:, columns]
              for name, fields in STATE_SUBSETS.items()}
    if frame_stack > 1:
        one_frame = state_columns(ONE_FRAME)

        def history(slots, columns=one_frame):
            return np.concatenate([states[s][:, columns] for s in replay.history_slots(slots, frame_stack,
                                                                                       history_stride)], axis=1)
        span = f"the last {frame_stack}, {history_stride} steps apart"
        inputs[f"position + attitude, {span}"] = history
        if replay.sensor_dim:
            inputs[f"position + attitude + sensors, {span}"] = lambda slots: np.concatenate(
                [states[slots][:, one_frame], replay.observations(slots, frame_stack, history_stride)[1]], axis=1)
    rows = {}
    for name, read in inputs.items():
        predict = fit_state_model(read(train), labels[train], updates)
        rows[name] = explained_variance(predict(read(held)), labels[held])
    for path in policies:
        predicted = normalise(actor_predictions(path, replay, held, minimum, maximum), minimum, maximum)
        rows[f"actor {path}"] = explained_variance(predicted, labels[held])
    return rows


def table(rows: dict) -> str:
    """Markdown: one row per model, one column per command (explained variance, %)."""
    lines = ["| explains the labels' variance (held out) | " + " | ".join(COMMANDS) + " |",
             "|---|" + "---|" * len(COMMANDS)]
    for name, explained in rows.items():
        cells = ["-" if np.isnan(e) else f"{100 * e:.0f}%" for e in explained]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv):
    del argv
    options = flags.FLAGS
    replay = ImageReplay.load(options.replay)
    print(table(imitation_gap(replay, options.policy or (), options.updates, options.frame_stack,
                              options.history_stride)))


if __name__ == "__main__":
    flags.DEFINE_string("replay", None, "A `dagger` run's replay file (runs/<run>/replay-<step>.npz).",
                        required=True)
    flags.DEFINE_multi_string("policy", None, "A policy.pt whose actor is scored on the held-out frames "
                              "(repeat for several).")
    flags.DEFINE_integer("updates", 6000, "Training steps of each state MLP.", lower_bound=1)
    flags.DEFINE_integer("frame_stack", 1, "With more than 1, also rows of the one-frame state over this "
                         "many frames (and the sensors' readings, where the replay stores them).", lower_bound=1)
    flags.DEFINE_integer("history_stride", 1, "Control steps between the frames of those rows.", lower_bound=1)
    app.run(main)
