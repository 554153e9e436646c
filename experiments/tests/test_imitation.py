"""The imitation-gap tool: state subsets explain exactly the labels that depend on them, and an actor's
score reads its frames and labels slot by slot."""

import pathlib

import numpy as np
import pytest
import torch

from experiments import imitation
from mjland.agent.policy import load_actor
from mjland.agent.buffer import ImageReplay
from mjland.tasks import STATE_SIZE

POLICY = pathlib.Path(__file__).resolve().parents[2] / "policies" / "land_case1.pt"
POSITION_ONLY, VELOCITY_ONLY = "position + attitude (one frame)", "+ velocity"


def test_state_columns_follow_the_layout():
    assert imitation.state_columns(("position", "attitude")) == [0, 1, 2, 6, 7, 8]
    assert imitation.state_columns(("attitude", "position")) == [0, 1, 2, 6, 7, 8]
    assert imitation.state_columns(imitation.STATE_SUBSETS["full state"]) == list(range(STATE_SIZE))
    with pytest.raises(ValueError, match="airspeed"):
        imitation.state_columns(("position", "airspeed"))


def test_explained_variance_by_hand():
    target = np.array([[0.0, 1.0, 3.0], [2.0, 1.0, 5.0]])
    predicted = np.array([[1.0, 1.0, 3.5], [1.0, 0.0, 4.5]])
    # Column 0: variance 1, error 1 -> 0. Column 1 is constant -> NaN. Column 2: variance 1, error 0.25.
    explained = imitation.explained_variance(predicted, target)
    assert explained[0] == pytest.approx(0.0)
    assert np.isnan(explained[1])
    assert explained[2] == pytest.approx(0.75)


def test_normalise_maps_each_range_to_plus_minus_one():
    minimum, maximum = np.array([-0.35, 0.0]), np.array([0.35, 1.0])
    np.testing.assert_allclose(imitation.normalise([[-0.35, 0.0], [0.35, 1.0], [0.0, 0.5]], minimum, maximum),
                               [[-1, -1], [1, 1], [0, 0]])


def _replay(label_of, capacity=3000, episode=60, image_shape=(8, 8, 1), seed=0, sensor_dim=0):
    """A replay of random frames, flight states (and sensor readings) whose labels are label_of(state,
    image); with `sensor_dim`, label_of(state, image, sensors, previous state), the previous state of an
    episode's first frame being its own."""
    rng = np.random.default_rng(seed)
    replay = ImageReplay(capacity, image_shape, state_dim=STATE_SIZE, label_dim=6, sensor_dim=sensor_dim)

    def draw():
        return (rng.integers(0, 256, image_shape, dtype=np.uint8), rng.normal(size=STATE_SIZE).astype(np.float32),
                rng.normal(size=sensor_dim).astype(np.float32) if sensor_dim else None)
    image, state, sensors = draw()
    previous = state
    replay.add_first(image, state, sensors)
    for step in range(capacity - 1):
        label = label_of(state, image, sensors, previous) if sensor_dim else label_of(state, image)
        previous = state
        image, state, sensors = draw()
        end = (step + 1) % episode == 0
        replay.add(np.zeros(6), 1.0, 0.0 if end else 1.0, image, state, label, next_sensors=sensors)
        if end and step < capacity - 2:
            image, state, sensors = draw()
            previous = state
            replay.add_first(image, state, sensors)
    return replay


def test_each_command_is_explained_only_by_the_rows_that_read_what_it_follows():
    """The aileron follows velocity, the elevator height (one frame), the rudder a sensor reading and the
    throttle where the frame before was (what only a history of frames shows)."""
    def label_of(state, image, sensors, previous):
        vy, z, x_before = state[4], state[2], previous[0]
        aileron, elevator = 0.3 * np.tanh(vy), 0.3 * np.tanh(z)
        return [aileron, -aileron, elevator, 0.3 * np.tanh(sensors[0]), 0.35, 0.5 + 0.4 * np.tanh(x_before)]
    # 200 updates: the rows asserted > 0.9 measured 0.948 and more (0.958 with 300), those < 0.1 below 0.
    rows = imitation.imitation_gap(_replay(label_of, sensor_dim=7), updates=200, frame_stack=2)
    history, sensors = "position + attitude, the last 2, 1 steps apart", \
        "position + attitude + sensors, the last 2, 1 steps apart"
    aileron, elevator, rudder, throttle = (imitation.COMMANDS.index(name) for name in
                                           ("left_aileron", "elevator", "rudder", "throttle"))
    assert rows[POSITION_ONLY][aileron] < 0.1          # velocity is not in the subset
    assert rows[POSITION_ONLY][elevator] > 0.9         # height is
    assert rows[VELOCITY_ONLY][aileron] > 0.9
    assert rows[VELOCITY_ONLY][elevator] > 0.9
    assert np.isnan(rows["full state"][imitation.COMMANDS.index("flaps")])   # a constant command
    assert rows["full state"][throttle] < 0.1 and rows[history][throttle] > 0.9
    assert rows["full state"][rudder] < 0.1 and rows[sensors][rudder] > 0.9


def test_an_actor_scores_its_own_commands_as_fully_explained():
    minimum, maximum = imitation.action_bounds()
    actor, _ = load_actor(str(POLICY), minimum, maximum)

    def own_command(state, image):
        with torch.no_grad():
            return actor(torch.as_tensor(image[None]))[0].numpy()
    replay = _replay(own_command, capacity=2000, image_shape=(128, 128, 1))
    rows = imitation.imitation_gap(replay, policies=[str(POLICY)], updates=1)
    explained = rows[f"actor {POLICY}"]
    varying = ~np.isnan(explained)
    assert varying.sum() >= 4
    assert np.all(explained[varying] > 0.999)


def test_a_replay_without_labels_is_refused_by_name():
    replay = ImageReplay(100, (8, 8, 1), state_dim=STATE_SIZE)
    with pytest.raises(ValueError, match="expert labels"):
        imitation.imitation_gap(replay)


def _add_episodes(replay, count, steps=50):
    """Appends `count` episodes of `steps` labelled transitions of blank frames."""
    for _ in range(count):
        replay.add_first(np.zeros((8, 8, 1), np.uint8), np.zeros(STATE_SIZE))
        for _ in range(steps):
            replay.add(np.zeros(6), 1.0, 1.0, np.zeros((8, 8, 1), np.uint8), np.zeros(STATE_SIZE), np.zeros(6))


def test_the_held_out_frames_are_the_latest_tenth_of_whole_episodes():
    replay = ImageReplay(1000, (8, 8, 1), state_dim=STATE_SIZE, label_dim=6)
    _add_episodes(replay, 20, steps=30)   # 31 slots each: 620 written, the ring not yet wrapped
    train, held = imitation.split(replay)
    # Episodes 18 and 19: their frames but each one's final frame (which starts no transition).
    np.testing.assert_array_equal(held, [s for s in range(18 * 31, 20 * 31) if (s + 1) % 31])
    assert len(train) + len(held) == len(replay) == 600
    # Wrapped, by 54 slots: the latest episodes again, wherever in the ring they lie (the partial oldest
    # one counts as an episode: 33 kept, 3 held out).
    _add_episodes(replay, 14, steps=30)
    _, held = imitation.split(replay)
    latest = [n % 1000 for n in range(31 * 31, 34 * 31) if (n + 1) % 31]
    np.testing.assert_array_equal(held, sorted(latest))


def test_a_replay_too_short_to_hold_out_is_refused():
    short = ImageReplay(3000, (8, 8, 1), state_dim=STATE_SIZE, label_dim=6)
    _add_episodes(short, 9)   # nine whole episodes: a tenth of them is not one
    with pytest.raises(ValueError, match="holds 9 episodes: holding out the latest 10% of them needs at least 10"):
        imitation.imitation_gap(short)
