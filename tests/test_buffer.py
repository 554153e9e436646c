"""ImageReplay: uint8 frames stored once, ring wraparound, terminal vs truncation, n-step, memory
check, checkpoints and bad input."""

import dm_env
import numpy as np
import pytest

from mjland.agent import buffer as buffer_module
from mjland.agent.history import History
from mjland.agent.buffer import ImageReplay

SHAPE = (4, 4, 1)


def _frame(episode, step):
    """A frame whose pixels encode (episode, step): pixel 0 the episode, pixel 1 the step."""
    image = np.zeros(SHAPE, np.uint8)
    image[0, 0, 0], image[0, 1, 0] = episode, step
    return image


def _tags(images):
    """(episode, step) pairs decoded from a batch of frames."""
    return images[:, 0, 0, 0].astype(int), images[:, 0, 1, 0].astype(int)


def _episode(buffer, episode, rewards, terminal, state_dim=0):
    """Adds one episode whose step t has reward rewards[t]; the last step is terminal or truncated."""
    state = (lambda t: np.full(state_dim, 100 * episode + t, np.float32)) if state_dim else (lambda t: None)
    buffer.add_first(_frame(episode, 0), state(0))
    for t, r in enumerate(rewards):
        discount = 0.0 if terminal and t == len(rewards) - 1 else 1.0
        buffer.add(np.full(buffer.action_dim, t, np.float32), r, discount, _frame(episode, t + 1), state(t + 1))


def test_uint8_round_trip_and_next_frame():
    rng = np.random.default_rng(0)
    buffer = ImageReplay(50, image_shape=(8, 8, 3), action_dim=2, state_dim=3)
    frames = rng.integers(0, 256, size=(11, 8, 8, 3), dtype=np.uint8)
    buffer.add_first(frames[0], np.zeros(3))
    for t in range(10):
        buffer.add([t, -t], 0.5, 1.0, frames[t + 1], np.full(3, t + 1.0))
    assert len(buffer) == 10
    batch = buffer.sample(200, rng)
    assert batch["image"].dtype == np.uint8 and batch["next_image"].dtype == np.uint8
    assert batch["image"].shape == (200, 8, 8, 3) and batch["state"].dtype == np.float32
    t = batch["action"][:, 0].astype(int)
    assert set(t) == set(range(10))
    np.testing.assert_array_equal(batch["image"], frames[t])
    np.testing.assert_array_equal(batch["next_image"], frames[t + 1])
    np.testing.assert_array_equal(batch["state"][:, 0], t)
    np.testing.assert_array_equal(batch["next_state"][:, 0], t + 1)


def _expected_transitions(writes, capacity):
    """The (episode, step) starts a ring of `capacity` slots may still sample, from the write log."""
    stored = writes[-capacity:]
    return {a for a, b in zip(stored, stored[1:]) if a[0] == b[0] and b[1] == a[1] + 1}


def test_ring_wraparound_never_mixes_episodes_or_laps():
    capacity, rng = 7, np.random.default_rng(1)
    buffer = ImageReplay(capacity, image_shape=SHAPE, action_dim=1)
    writes = []
    for episode, length in enumerate([3, 1, 5, 2, 9, 4, 6, 2, 3, 1, 7, 2]):
        _episode(buffer, episode, [1.0] * length, terminal=episode % 2 == 0)
        writes += [(episode, t) for t in range(length + 1)]
        expected = _expected_transitions(writes, capacity)
        assert len(buffer) == len(expected)
        if not expected:
            continue
        batch = buffer.sample(300, rng, n_step=3, gamma=0.5)
        episodes, steps = _tags(batch["image"])
        next_episodes, next_steps = _tags(batch["next_image"])
        assert set(zip(episodes, steps)) == expected   # overwritten transitions never come back
        assert np.all(next_episodes == episodes)
        assert np.all((next_steps > steps) & (next_steps <= steps + 3))
        # next_image is a frame still in the ring, not one from an overwritten lap.
        assert all((e, s) in writes[-capacity:] for e, s in zip(next_episodes, next_steps))


def test_episodes_are_numbered_in_the_order_written_from_the_oldest_kept():
    capacity = 7
    buffer = ImageReplay(capacity, image_shape=SHAPE, action_dim=1)
    written = 0
    for episode, length in enumerate([3, 1, 5, 2, 9, 4, 1]):
        _episode(buffer, episode, [1.0] * length, terminal=episode % 2 == 0)
        written += length + 1
        slots = np.arange(min(written, capacity))
        kept, _ = _tags(buffer.observations(slots)[0])
        # The oldest episode the ring still holds is 0, however much of it was overwritten.
        np.testing.assert_array_equal(buffer.episode_numbers(slots), np.searchsorted(np.unique(kept), kept))


def test_episode_longer_than_capacity():
    buffer = ImageReplay(5, image_shape=SHAPE, action_dim=1)
    _episode(buffer, 0, [1.0] * 12, terminal=False)
    assert len(buffer) == 4   # frames 8..12 are stored, so 8->9 ... 11->12
    batch = buffer.sample(100, np.random.default_rng(0), n_step=3)
    _, steps = _tags(batch["image"])
    _, next_steps = _tags(batch["next_image"])
    assert set(steps) == {8, 9, 10, 11}
    np.testing.assert_array_equal(next_steps, np.minimum(steps + 3, 12))


def test_terminal_and_truncation():
    rng = np.random.default_rng(2)
    buffer = ImageReplay(40, image_shape=SHAPE, action_dim=1)
    _episode(buffer, 1, [1.0, 2.0], terminal=True)
    _episode(buffer, 2, [3.0, 4.0], terminal=False)
    _episode(buffer, 3, [5.0], terminal=False)
    assert len(buffer) == 5
    batch = buffer.sample(500, rng, gamma=0.9)
    assert "state" not in batch and "next_state" not in batch   # state_dim 0
    episodes, steps = _tags(batch["image"])
    next_episodes, next_steps = _tags(batch["next_image"])
    last = (episodes == 1) & (steps == 1)
    assert last.any() and np.all(batch["discount"][last] == 0)
    assert np.all(batch["discount"][(episodes == 1) & (steps == 0)] == np.float32(0.9))
    truncated = (episodes == 2) & (steps == 1)
    assert truncated.any() and np.allclose(batch["discount"][truncated], 0.9)
    assert np.all(next_steps[truncated] == 2) and np.all(next_episodes[truncated] == 2)
    assert np.all(next_episodes == episodes)   # no first frame of the next episode as next_image
    assert not np.any(next_steps == 0)


def _by_start(batch, episode):
    """{step: (reward, discount, next step)} of one episode's sampled starts, checked to agree."""
    episodes, steps = _tags(batch["image"])
    next_episodes, next_steps = _tags(batch["next_image"])
    assert np.all(next_episodes == episodes)
    out = {}
    for e, s, r, d, n in zip(episodes, steps, batch["reward"], batch["discount"], next_steps):
        if e == episode:
            assert out.setdefault(int(s), (r, d, int(n))) == (r, d, int(n))
    return out


@pytest.mark.parametrize("terminal", [True, False])
def test_n_step_returns(terminal):
    buffer = ImageReplay(30, image_shape=SHAPE, action_dim=1)
    _episode(buffer, 1, [1.0, 2.0, 3.0, 4.0, 5.0], terminal=terminal)
    _episode(buffer, 2, [100.0, 100.0], terminal=False)   # must never leak into episode 1
    batch = buffer.sample(1000, np.random.default_rng(3), n_step=3, gamma=0.9)
    starts = _by_start(batch, episode=1)
    end_discount = 0.0 if terminal else 1.0
    expected = {
        0: (1 + 0.9 * 2 + 0.81 * 3, 0.729, 3),          # mid-episode: full 3 steps
        1: (2 + 0.9 * 3 + 0.81 * 4, 0.729, 4),
        2: (3 + 0.9 * 4 + 0.81 * 5, 0.729 * end_discount, 5),
        3: (4 + 0.9 * 5, 0.81 * end_discount, 5),          # cut at the episode end after 2 steps
        4: (5.0, 0.9 * end_discount, 5),
    }
    for step, (reward, discount, next_step) in expected.items():
        got = starts.get(step)
        assert got is not None, f"start {step} never sampled"
        np.testing.assert_allclose(got[:2], (reward, discount), rtol=1e-6, atol=1e-7)
        assert got[2] == next_step


def test_n_step_stops_at_mid_chain_terminal_with_state():
    buffer = ImageReplay(20, image_shape=SHAPE, action_dim=1, state_dim=2)
    _episode(buffer, 1, [1.0, 2.0], terminal=True, state_dim=2)
    _episode(buffer, 2, [7.0, 8.0, 9.0], terminal=False, state_dim=2)
    batch = buffer.sample(400, np.random.default_rng(4), n_step=5, gamma=0.5)
    episodes, steps = _tags(batch["image"])
    first = (episodes == 1) & (steps == 0)
    np.testing.assert_allclose(batch["reward"][first], 1 + 0.5 * 2)
    assert np.all(batch["discount"][first] == 0)
    np.testing.assert_array_equal(batch["next_state"][first], np.full((first.sum(), 2), 102))
    np.testing.assert_array_equal(batch["state"][:, 0], 100 * episodes + steps)


def test_bytes_per_transition_and_memory_check(monkeypatch):
    with_state = ImageReplay(10, state_dim=21)
    assert with_state.bytes_per_transition == 128 * 128 + 6 * 4 + 4 + 4 + 21 * 4 + 1 == 16501
    assert with_state.nbytes == 10 * 16501 == ImageReplay.required_bytes(10, state_dim=21)
    assert ImageReplay(10).bytes_per_transition == 16417
    monkeypatch.setattr(buffer_module, "available_memory", lambda: 10 * 2 ** 20)
    fits = int(0.8 * 10 * 2 ** 20 // 16501)   # 508
    assert ImageReplay(fits, state_dim=21).capacity == fits
    with pytest.raises(MemoryError, match=rf"capacity 100000 .*16501 bytes.*largest capacity .* is {fits}\b"):
        ImageReplay(100_000, state_dim=21)
    with pytest.raises(MemoryError, match=rf"is {int(0.4 * 10 * 2 ** 20 // 16501)}\b"):
        ImageReplay(fits + 1, state_dim=21, memory_fraction=0.4)
    monkeypatch.setattr(buffer_module, "available_memory", lambda: None)
    ImageReplay(10_000, state_dim=21)   # no information about memory: no check


def test_available_memory_reads_the_system():
    available = buffer_module.available_memory()
    assert available is None or available > 0


def _filled(capacity, episodes, state_dim=2):
    buffer = ImageReplay(capacity, image_shape=SHAPE, action_dim=1, state_dim=state_dim)
    rng = np.random.default_rng(5)
    for episode in range(episodes):
        _episode(buffer, episode, list(rng.normal(size=rng.integers(1, 6))), terminal=episode % 3 == 0,
                 state_dim=state_dim)
    return buffer


def _assert_same_batches(a, b):
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
        assert a[key].dtype == b[key].dtype


def test_save_load_round_trip(tmp_path):
    path = str(tmp_path / "replay.ckpt")
    buffer = _filled(25, 12)
    buffer.add_first(_frame(99, 0), np.zeros(2))   # an open episode survives the checkpoint
    buffer.save(path)
    assert not (tmp_path / "replay.ckpt.tmp").exists()
    loaded = ImageReplay.load(path)
    assert len(loaded) == len(buffer) and loaded.capacity == 25 and loaded.state_dim == 2
    _assert_same_batches(buffer.sample(64, np.random.default_rng(7), n_step=3),
                         loaded.sample(64, np.random.default_rng(7), n_step=3))
    for b in (buffer, loaded):   # both continue the same episode in the same slots
        b.add([1.0], 2.0, 1.0, _frame(99, 1), np.ones(2))
    _assert_same_batches(buffer.sample(64, np.random.default_rng(8), n_step=2),
                         loaded.sample(64, np.random.default_rng(8), n_step=2))


def test_half_full_checkpoint_is_smaller(tmp_path):
    half, full = ImageReplay(200, image_shape=(32, 32, 1), action_dim=1), ImageReplay(200, (32, 32, 1), 1)
    for buffer, steps in ((half, 99), (full, 400)):
        buffer.add_first(np.zeros((32, 32, 1), np.uint8))
        for _ in range(steps):
            buffer.add([0.0], 0.0, 1.0, np.zeros((32, 32, 1), np.uint8))
    half.save(str(tmp_path / "half"))
    full.save(str(tmp_path / "full"))
    half_size, full_size = (tmp_path / "half").stat().st_size, (tmp_path / "full").stat().st_size
    assert full_size > 200 * 32 * 32 and half_size < 0.55 * full_size
    assert len(ImageReplay.load(str(tmp_path / "half"))) == 99


def test_load_rejects_bad_files(tmp_path):
    path = tmp_path / "replay.npz"
    _filled(25, 6).save(str(path))
    data = path.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:])
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    for bad in (truncated, corrupt, other, tmp_path / "missing.npz"):
        with pytest.raises(ValueError, match=bad.name):
            ImageReplay.load(str(bad))
    with pytest.raises(ValueError, match="not an ImageReplay file"):
        ImageReplay.load(str(other))


def test_bad_input():
    buffer = ImageReplay(10, image_shape=SHAPE, action_dim=2, state_dim=0)
    with pytest.raises(ValueError, match="add_first"):
        buffer.add([0.0, 0.0], 0.0, 1.0, _frame(0, 1))
    with pytest.raises(ValueError, match="uint8"):
        buffer.add_first(_frame(0, 0).astype(np.float32))
    with pytest.raises(ValueError, match="shape"):
        buffer.add_first(np.zeros((4, 4), np.uint8))
    buffer.add_first(_frame(0, 0))
    with pytest.raises(ValueError, match="reward must be finite"):
        buffer.add([0.0, 0.0], float("nan"), 1.0, _frame(0, 1))
    with pytest.raises(ValueError, match="action must be finite"):
        buffer.add([np.inf, 0.0], 0.0, 1.0, _frame(0, 1))
    with pytest.raises(ValueError, match="action shape"):
        buffer.add([0.0], 0.0, 1.0, _frame(0, 1))
    with pytest.raises(ValueError, match="state"):
        buffer.add([0.0, 0.0], 0.0, 1.0, _frame(0, 1), np.zeros(3))
    with pytest.raises(ValueError, match="at least 1 valid transition"):
        buffer.sample(4, np.random.default_rng(0))   # failed adds left nothing behind
    buffer.add([0.0, 0.0], 0.0, 0.0, _frame(0, 1))
    with pytest.raises(ValueError, match="add_first"):   # a terminal step closes the episode
        buffer.add([0.0, 0.0], 0.0, 1.0, _frame(0, 2))
    with pytest.raises(ValueError, match=r"state of shape \(3,\)"):
        ImageReplay(10, image_shape=SHAPE, state_dim=3).add_first(_frame(0, 0))


def test_expert_labels_are_stored_sampled_and_saved(tmp_path):
    buffer = ImageReplay(20, image_shape=SHAPE, action_dim=1, label_dim=2)
    buffer.add_first(_frame(0, 0))
    for step in range(1, 6):
        buffer.add([0.0], 0.0, 1.0, _frame(0, step), label=[step - 1, -(step - 1)])
    batch = buffer.sample(32, np.random.default_rng(0))
    started = _tags(batch["image"])[1]   # the label belongs to the frame a transition starts from
    np.testing.assert_array_equal(batch["label"], np.stack([started, -started], 1))
    path = str(tmp_path / "labelled.npz")
    buffer.save(path)
    loaded = ImageReplay.load(path)
    assert loaded.label_dim == 2
    _assert_same_batches(buffer.sample(16, np.random.default_rng(1)), loaded.sample(16, np.random.default_rng(1)))
    with pytest.raises(ValueError, match="label of shape"):
        buffer.add([0.0], 0.0, 1.0, _frame(0, 6))
    with pytest.raises(ValueError, match="stores no label"):
        unlabelled = ImageReplay(5, image_shape=SHAPE, action_dim=1)
        unlabelled.add_first(_frame(0, 0))
        unlabelled.add([0.0], 0.0, 1.0, _frame(0, 1), label=[1.0, 2.0])


def test_files_of_another_format_version_are_refused_by_name(tmp_path):
    buffer = _filled(25, 6)
    path = str(tmp_path / "v1.npz")
    arrays = {name: getattr(buffer, "_" + name)[:buffer._size] for name in buffer_module._RING_FIELDS if name != "label"}
    meta = dict(magic=np.array(buffer_module._MAGIC), version=np.array(1), capacity=np.array(25),
                image_shape=np.array(SHAPE), action_dim=np.array(1), state_dim=np.array(2),
                pos=np.array(buffer._pos), open=np.array(buffer._open), size=np.array(buffer._size))
    with open(path, "wb") as f:
        np.savez(f, **meta, **arrays)
    with pytest.raises(ValueError, match=r"v1.npz.*version 1 .*this mjland reads versions \(2, 3\)"):
        ImageReplay.load(path)


def test_a_version_2_file_from_before_the_sensors_loads_without_them(tmp_path):
    """Runs checkpointed before the sensors were stored resume: their replays read as sensor_dim 0."""
    buffer = _filled(25, 6)
    path = str(tmp_path / "v2.npz")
    arrays = {name: getattr(buffer, "_" + name)[:buffer._size] for name in buffer_module._RING_FIELDS
              if name != "sensors"}
    meta = dict(magic=np.array(buffer_module._MAGIC), version=np.array(2), capacity=np.array(25),
                image_shape=np.array(SHAPE), action_dim=np.array(1), state_dim=np.array(2), label_dim=np.array(0),
                pos=np.array(buffer._pos), open=np.array(buffer._open), size=np.array(buffer._size))
    with open(path, "wb") as f:
        np.savez(f, **meta, **arrays)
    loaded = ImageReplay.load(path)
    assert loaded.sensor_dim == 0
    _assert_same_batches(buffer.sample(16, np.random.default_rng(1)), loaded.sample(16, np.random.default_rng(1)))


@pytest.mark.parametrize("capacity, stride", [(60, 1), (23, 1), (60, 3), (23, 3)])   # 23: the ring has
def test_histories_stay_in_their_episode_and_match_acting(capacity, stride):        # overwritten episode 0's start
    """Each stacked image holds its frame and the k - 1 frames `stride` steps apart before it in its
    episode, the first frame kept standing in for earlier ones, and the sensor readings are stacked
    with them, exactly as `History` builds them while acting."""
    buffer = ImageReplay(capacity, image_shape=SHAPE, action_dim=1, sensor_dim=2)
    acted = {}

    def reading(episode, step):
        return np.array([episode, step], np.float32)
    for episode, length in enumerate([4, 7, 2, 9]):
        history = History(3, stride, sensors=True)
        timestep = dm_env.restart({"image": _frame(episode, 0), "sensors": reading(episode, 0)})
        acted[(episode, 0)] = history(timestep)
        buffer.add_first(_frame(episode, 0), sensors=reading(episode, 0))
        for step in range(1, length + 1):
            timestep = dm_env.transition(0.0, {"image": _frame(episode, step), "sensors": reading(episode, step)})
            acted[(episode, step)] = history(timestep)
            buffer.add([0.0], 0.0, 1.0, _frame(episode, step), next_sensors=reading(episode, step))
    kept_episodes, kept_steps = _tags(buffer._frame)
    first_kept = {e: min(s for ke, s in zip(kept_episodes, kept_steps) if ke == e) for e in set(kept_episodes)}
    batch = buffer.sample(200, np.random.default_rng(3), n_step=2, frame_stack=3, stride=stride)
    for prefix in ("", "next_"):
        images, sensors = batch[prefix + "image"], batch[prefix + "sensors"]
        assert images.shape == (200, 4, 4, 3) and sensors.shape == (200, 6)
        for stack, readings in zip(images, sensors):
            episodes, steps = _tags(np.moveaxis(stack, -1, 0)[..., None])
            episode, step, first = episodes[-1], steps[-1], first_kept[episodes[-1]]
            assert list(episodes) == [episode] * 3
            assert list(steps) == [max(step - 2 * stride, first), max(step - stride, first), step]
            np.testing.assert_array_equal(readings, np.stack([episodes, steps], 1).reshape(-1))
            if first == 0:   # the whole episode is kept: the history it was acted on
                np.testing.assert_array_equal(stack, acted[(episode, step)][0])
                np.testing.assert_array_equal(readings, acted[(episode, step)][1])
    assert capacity == 60 or first_kept[0] > 0


def test_sensor_readings_are_checked_and_saved(tmp_path):
    buffer = ImageReplay(20, image_shape=SHAPE, action_dim=1, sensor_dim=7)
    with pytest.raises(ValueError, match=r"sensors of shape \(7,\)"):
        buffer.add_first(_frame(0, 0))
    buffer.add_first(_frame(0, 0), sensors=np.zeros(7))
    with pytest.raises(ValueError, match="sensors must be finite"):
        buffer.add([0.0], 0.0, 1.0, _frame(0, 1), next_sensors=np.full(7, np.nan))
    for step in range(1, 6):
        buffer.add([0.0], 0.0, 1.0, _frame(0, step), next_sensors=np.full(7, step))
    path = str(tmp_path / "sensors.npz")
    buffer.save(path)
    loaded = ImageReplay.load(path)
    assert loaded.sensor_dim == 7
    _assert_same_batches(buffer.sample(16, np.random.default_rng(1), frame_stack=2),
                         loaded.sample(16, np.random.default_rng(1), frame_stack=2))
    assert ImageReplay.required_bytes(1, SHAPE, 1, sensor_dim=7) == ImageReplay.required_bytes(1, SHAPE, 1) + 28
    with pytest.raises(ValueError, match="stores no sensors"):
        ImageReplay(5, image_shape=SHAPE, action_dim=1).add_first(_frame(0, 0), sensors=np.zeros(7))


def test_reading_by_slot_gives_what_sample_gives():
    """valid_slots, observations, states and labels read the transitions sample() draws from, slot by slot,
    and the arrays they return cannot write into the buffer."""
    buffer = ImageReplay(30, image_shape=SHAPE, action_dim=1, state_dim=2, label_dim=1)
    for episode, length in enumerate([5, 8]):
        buffer.add_first(_frame(episode, 0), [episode, 0])
        for step in range(1, length + 1):
            buffer.add([0.0], 0.0, 1.0, _frame(episode, step), [episode, step], label=[10 * episode + step])
    slots = buffer.valid_slots()
    assert len(slots) == len(buffer) == 13
    np.testing.assert_array_equal(buffer.labels()[slots, 0], [1, 2, 3, 4, 5, 11, 12, 13, 14, 15, 16, 17, 18])
    np.testing.assert_array_equal(buffer.states()[slots], [[e, s] for e, n in ((0, 5), (1, 8)) for s in range(n)])
    episodes, steps = _tags(np.moveaxis(buffer.observations(slots[[1, 5]], frame_stack=3)[0], -1, 1).reshape(-1, *SHAPE))
    assert list(episodes) == [0, 0, 0, 1, 1, 1] and list(steps) == [0, 0, 1, 0, 0, 0]
    for view in (buffer.states(), buffer.labels()):
        with pytest.raises(ValueError):
            view[0] = 0.0
