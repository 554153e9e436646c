"""Replay memory for image observations: each frame stored once, uint8, in a preallocated ring.

Layout (one row per slot i of a ring of `capacity` slots, all arrays allocated up front):

    frame[i]     uint8   image_shape       the observation written into slot i
    state[i]     float32 (state_dim,)      privileged state for an asymmetric critic (may be 0 wide)
    action[i]    float32 (action_dim,)     } the transition that starts at slot i:
    reward[i]    float32                   } frame i -> frame (i + 1) % capacity,
    discount[i]  float32                   } 0 for a terminal step, 1 otherwise (truncation keeps 1)
    label[i]     float32 (label_dim,)      } an expert's command for frame i (DAgger; may be 0 wide)
    sensors[i]   float32 (sensor_dim,)     the onboard sensors' reading with frame i (may be 0 wide)
    valid[i]     bool                      } True while both of its frames belong to one episode

An episode of T steps uses T + 1 slots; its final frame has no valid transition after it, so the
first frame of the next episode is never paired with it. n-step returns are built at sample time
by following the chain of valid transitions.

Bytes per transition = H*W*C + 4*action_dim + 4 + 4 + 4*state_dim + 4*label_dim + 4*sensor_dim + 1. At the
default shapes (128x128x1 frames, 6 actions, no labels or sensors) that is 16,384 + 24 + 4 + 4 + 84 + 1 =
16,501 B with state_dim=21
(16,417 B without state): about 1.65 GB per 100k transitions. Storing the frame once instead of
as obs + next_obs halves the image memory, and uint8 instead of float32 quarters it again.
"""

import os
import zipfile

import numpy as np

from mjland.files import atomic_write

_GIB = 2.0 ** 30
_MAGIC = "mjland.ImageReplay"
_VERSION = 3
_READABLE_VERSIONS = (2, 3)   # version 2 files predate the sensors: they load with sensor_dim 0
_RING_FIELDS = ("frame", "state", "action", "reward", "discount", "label", "sensors", "valid")
_META_FIELDS = ("capacity", "image_shape", "action_dim", "state_dim", "label_dim", "sensor_dim", "pos", "open",
                "size")
_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0,
                   (2, 0): np.lib.format.read_array_header_2_0}


def available_memory():
    """Bytes of memory available to a new allocation, or None where the system does not say.

    Reads MemAvailable from /proc/meminfo (it counts reclaimable page cache), falling back to the
    free physical pages from sysconf.
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


class ImageReplay:
    """Ring buffer of uint8 frames with per-slot transitions and n-step sampling.

    Args:
        capacity: number of slots (frames); at least 2.
        image_shape: shape of one frame, e.g. (128, 128, 1); frames must be uint8.
        action_dim: width of an action.
        state_dim: width of the privileged state stored with each frame (0: none).
        label_dim: width of the expert label stored with each transition (0: none).
        sensor_dim: width of the sensor reading stored with each frame (0: none).
        memory_fraction: the buffer may use at most this fraction of the available memory.
    """

    def __init__(self, capacity, image_shape=(128, 128, 1), action_dim=6, state_dim=0, label_dim=0,
                 sensor_dim=0, memory_fraction=0.8):
        capacity, image_shape = int(capacity), tuple(int(n) for n in image_shape)
        action_dim, state_dim, label_dim, sensor_dim = int(action_dim), int(state_dim), int(label_dim), int(sensor_dim)
        if capacity < 2:
            raise ValueError(f"capacity must be at least 2 (a frame and its successor), got {capacity}")
        if not 0.0 < memory_fraction <= 1.0:
            raise ValueError(f"memory_fraction must be in (0, 1], got {memory_fraction}")
        self._check_memory(capacity, image_shape, action_dim, state_dim, label_dim, sensor_dim, memory_fraction)
        self.capacity, self.image_shape = capacity, image_shape
        self.action_dim, self.state_dim, self.label_dim, self.sensor_dim = action_dim, state_dim, label_dim, sensor_dim
        self._frame = np.zeros((capacity,) + image_shape, np.uint8)
        self._state = np.zeros((capacity, state_dim), np.float32)
        self._action = np.zeros((capacity, action_dim), np.float32)
        self._reward = np.zeros(capacity, np.float32)
        self._discount = np.zeros(capacity, np.float32)
        self._label = np.zeros((capacity, label_dim), np.float32)
        self._sensors = np.zeros((capacity, sensor_dim), np.float32)
        self._valid = np.zeros(capacity, bool)
        # Slot of the latest frame; starting at the last slot makes the first frame land in slot 0.
        self._pos = capacity - 1
        self._open = False
        self._size = 0   # slots written so far (capacity once the ring has wrapped)

    # -- memory ---------------------------------------------------------------------------------

    @staticmethod
    def required_bytes(capacity, image_shape=(128, 128, 1), action_dim=6, state_dim=0, label_dim=0, sensor_dim=0):
        """Bytes the buffer's arrays take.

        Args:
            capacity: number of slots.
            image_shape: shape of one uint8 frame.
            action_dim: width of an action.
            state_dim: width of the stored state.
            label_dim: width of the stored expert label.
            sensor_dim: width of the stored sensor reading.
        """
        per_slot = (int(np.prod(image_shape)) + 4 * action_dim + 4 + 4 + 4 * state_dim + 4 * label_dim
                    + 4 * sensor_dim + 1)
        return int(capacity) * per_slot

    @classmethod
    def _check_memory(cls, capacity, image_shape, action_dim, state_dim, label_dim, sensor_dim, fraction):
        """Raises MemoryError before allocating when the buffer would not fit.

        np.zeros commits pages lazily, so without this check the failure would come hours later.

        Args:
            capacity, image_shape, action_dim, state_dim, label_dim, sensor_dim: as in the constructor.
            fraction: the share of the available memory the buffer may use.
        """
        available = available_memory()
        if available is None:
            return
        required = cls.required_bytes(capacity, image_shape, action_dim, state_dim, label_dim, sensor_dim)
        budget = fraction * available
        if required <= budget:
            return
        per_transition = required // capacity
        raise MemoryError(
            f"ImageReplay capacity {capacity} needs {per_transition} bytes per transition, "
            f"{required / _GIB:.2f} GiB in all, but only {available / _GIB:.2f} GiB is available; "
            f"the largest capacity that fits in {fraction:.0%} of it is {int(budget // per_transition)}")

    @property
    def nbytes(self):
        """Total bytes of the buffer's arrays."""
        return sum(getattr(self, "_" + name).nbytes for name in _RING_FIELDS)

    @property
    def bytes_per_transition(self):
        """Bytes of all arrays divided by the capacity."""
        return self.nbytes // self.capacity

    def __len__(self):
        """Number of valid (sampleable) transitions."""
        return int(np.count_nonzero(self._valid))

    # -- reading by slot ------------------------------------------------------------------------

    def valid_slots(self) -> np.ndarray:
        """Slot indices of the valid transitions, ascending."""
        return np.flatnonzero(self._valid)

    def observations(self, slots, frame_stack=1, stride=1) -> tuple:
        """The observations at slot indices, stacked as sample() stacks them: the images (N, H, W, k*C)
        and the sensor readings (N, k*sensor_dim), or None when the buffer stores none."""
        history = self.history_slots(slots, frame_stack, stride)
        return (self._stacked(self._frame, history),
                self._stacked(self._sensors, history) if self.sensor_dim else None)

    def episode_numbers(self, slots) -> np.ndarray:
        """The episode of the frame at each slot, numbered in the order written: 0 is the oldest episode
        the ring holds (in a wrapped ring, the remains of one whose start was overwritten); -1 for a slot
        never written."""
        oldest = (self._pos + 1 - self._size) % self.capacity
        written = (oldest + np.arange(self._size)) % self.capacity
        # A frame starts an episode unless a valid transition leads to it (never so for the oldest: the
        # slot before it is the latest frame, or unwritten).
        starts = ~self._valid[(written - 1) % self.capacity]
        numbers = np.full(self.capacity, -1)
        numbers[written] = np.cumsum(starts) - 1
        return numbers[np.asarray(slots)]

    def history_slots(self, slots, frame_stack=1, stride=1) -> list:
        """The k slot arrays whose frames sample() stacks for the transitions at `slots`, oldest first."""
        return self._history(np.asarray(slots), frame_stack, stride)

    def states(self) -> np.ndarray:
        """The privileged state of every slot (capacity, state_dim), a read-only view."""
        return self._read_only(self._state)

    def labels(self) -> np.ndarray:
        """The expert label of every slot's transition (capacity, label_dim), a read-only view."""
        return self._read_only(self._label)

    @staticmethod
    def _read_only(array):
        view = array.view()
        view.flags.writeable = False
        return view

    # -- writing --------------------------------------------------------------------------------

    def add_first(self, image, state=None, sensors=None):
        """Starts an episode by writing its first frame.

        Args:
            image: uint8 array of image_shape.
            state: float array (state_dim,), or None when state_dim is 0.
            sensors: float array (sensor_dim,), or None when sensor_dim is 0.
        """
        image, state = self._check_image(image), self._check_state(state)
        sensors = self._check_optional(sensors, self.sensor_dim, "sensors")
        # No link from the previous slot: it holds the last frame written, whose valid flag was
        # cleared then, so the previous episode's final frame never pairs with this one.
        self._write_frame(image, state, sensors)
        self._open = True

    def add(self, action, reward, discount, next_image, next_state=None, label=None, next_sensors=None):
        """Records one env step: the transition from the latest frame to next_image.

        A terminal step (discount 0) closes the episode; the next one starts with add_first.

        Args:
            action: the action taken, shape (action_dim,).
            reward: the reward received, finite.
            discount: 0 for a terminal step, 1 otherwise (a time-limit truncation keeps 1).
            next_image: uint8 array of image_shape, the frame after the step.
            next_state: float array (state_dim,) after the step, or None when state_dim is 0.
            label: the expert's command for the frame the step started from (label_dim,), or
                None when label_dim is 0.
            next_sensors: the sensor reading with next_image (sensor_dim,), or None when sensor_dim is 0.
        """
        if not self._open:
            raise ValueError("add() needs an open episode: call add_first() first "
                             "(also after a terminal step)")
        action = self._check_vector(action, self.action_dim, "action")
        reward = self._check_scalar(reward, "reward")
        discount = self._check_scalar(discount, "discount")
        if not 0.0 <= discount <= 1.0:
            raise ValueError(f"discount must be in [0, 1], got {discount}")
        next_image, next_state = self._check_image(next_image), self._check_state(next_state)
        label = self._check_optional(label, self.label_dim, "label")
        next_sensors = self._check_optional(next_sensors, self.sensor_dim, "sensors")
        p = self._pos
        self._write_frame(next_image, next_state, next_sensors)
        self._action[p], self._reward[p], self._discount[p], self._label[p] = action, reward, discount, label
        self._valid[p] = True
        self._open = discount > 0.0

    def _write_frame(self, image, state, sensors):
        """Writes a frame (with its state and sensor reading) into the next slot, which becomes the latest."""
        q = (self._pos + 1) % self.capacity
        self._frame[q], self._state[q], self._sensors[q] = image, state, sensors
        # The old transition from q led to a frame about to be overwritten; the one into q (from
        # the previous slot) is either being written by add() or was cleared with that slot.
        self._valid[q] = False
        self._pos = q
        self._size = max(self._size, q + 1)

    def _check_image(self, image):
        """Returns image if it is a uint8 array of image_shape, else raises ValueError."""
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise ValueError(f"image must be a uint8 numpy array, got {getattr(image, 'dtype', type(image))}")
        if image.shape != self.image_shape:
            raise ValueError(f"image shape must be {self.image_shape}, got {image.shape}")
        return image

    def _check_state(self, state):
        """Returns state as float32 (state_dim,), an empty row when state_dim is 0."""
        return self._check_optional(state, self.state_dim, "state")

    @classmethod
    def _check_optional(cls, value, width, name):
        """Returns a stored-if-configured vector as float32 (width,), an empty row when width is 0."""
        if width == 0:
            if value is not None:
                raise ValueError(f"this buffer stores no {name} ({name}_dim=0) but a {name} was given")
            return np.zeros(0, np.float32)
        if value is None:
            raise ValueError(f"a {name} of shape ({width},) is required ({name}_dim={width})")
        return cls._check_vector(value, width, name)

    @staticmethod
    def _check_vector(value, width, name):
        """Returns value as a finite float32 vector of the given width."""
        value = np.asarray(value, np.float32)
        if value.shape != (width,):
            raise ValueError(f"{name} shape must be ({width},), got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name} must be finite, got {value}")
        return value

    @staticmethod
    def _check_scalar(value, name):
        """Returns value as a finite float (checked at float32, the stored precision)."""
        value = np.asarray(value, np.float32)
        if value.shape != ():
            raise ValueError(f"{name} must be a scalar, got shape {value.shape}")
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        return float(value)

    # -- sampling -------------------------------------------------------------------------------

    def sample(self, batch_size, rng, n_step=1, gamma=0.99, frame_stack=1, stride=1):
        """Draws transitions uniformly among the valid ones, with n-step returns.

        The n-step chain stops early at a terminal step (its reward included, discount 0) and
        where the chain of valid transitions ends (the final frame of a truncated episode).

        Args:
            batch_size: number of transitions B.
            rng: np.random.Generator that draws the indices.
            n_step: the most steps k summed per transition.
            gamma: per-step discount factor.
            frame_stack: images per observation k: each image and next_image is the frame with the
                k - 1 before it in its episode, oldest first along the last axis, the episode's
                first frame standing in for frames before it (as `History` does while acting;
                where the ring has overwritten an episode's start, its oldest kept frame does).
            stride: slots between two stacked frames (and sensor readings), as `History` keeps them.

        Returns:
            dict of image (B,H,W,k*C) uint8, state (B,state_dim) float32 (only if state_dim > 0),
            action (B,A), label (B,label_dim) (only if label_dim > 0), reward (B,) =
            sum_j gamma^j r_{i+j}, discount (B,) = gamma^k times the per-step discounts,
            next_image and next_state k steps later, and with sensor_dim > 0 sensors and next_sensors
            (B, k*sensor_dim), stacked as the images.
        """
        if n_step < 1:
            raise ValueError(f"n_step must be at least 1, got {n_step}")
        starts = np.flatnonzero(self._valid)
        if len(starts) < 1:
            raise ValueError("sample() needs at least 1 valid transition (a frame and its "
                             "successor in one episode); the buffer holds none")
        idx = starts[rng.integers(0, len(starts), size=batch_size)]
        reward, discount, nxt = self._n_step(idx, n_step, gamma)
        now, later = self._history(idx, frame_stack, stride), self._history(nxt, frame_stack, stride)
        batch = {"image": self._stacked(self._frame, now), "action": self._action[idx],
                 "reward": reward, "discount": discount, "next_image": self._stacked(self._frame, later)}
        if self.state_dim:
            batch["state"], batch["next_state"] = self._state[idx], self._state[nxt]
        if self.label_dim:
            batch["label"] = self._label[idx]
        if self.sensor_dim:
            batch["sensors"], batch["next_sensors"] = self._stacked(self._sensors, now), self._stacked(self._sensors, later)
        return batch

    def _history(self, idx, frames, stride):
        """The slots of the frames at idx and of the frames - 1 before each in its episode, `stride` slots
        apart, oldest first."""
        if frames < 1 or stride < 1:
            raise ValueError(f"frame_stack and stride must be at least 1, got {frames} and {stride}")
        slots, current = [idx], idx
        for back in range(1, (frames - 1) * stride + 1):
            before = (current - 1) % self.capacity
            # A valid transition from the slot before leads here: the same episode. Else the
            # episode's first frame stands in (a wrapped ring's latest slot is never valid).
            current = np.where(self._valid[before], before, current)
            if back % stride == 0:
                slots.insert(0, current)
        return slots

    @staticmethod
    def _stacked(ring, slots):
        """The rows of `ring` at each of `slots`, joined along the last axis."""
        return np.concatenate([ring[s] for s in slots], axis=-1)

    def _n_step(self, idx, n_step, gamma):
        """Returns the n-step reward, discount and index of the frame k steps after idx."""
        reward = self._reward[idx].astype(np.float64)
        discount = gamma * self._discount[idx].astype(np.float64)
        nxt = (idx + 1) % self.capacity
        for _ in range(n_step - 1):
            # A chain ends where no valid transition follows: after a terminal step (add() closes
            # the episode there) or the final frame of a truncated one. Ended chains stay put.
            going = self._valid[nxt]
            j = nxt[going]
            reward[going] += discount[going] * self._reward[j]
            discount[going] *= gamma * self._discount[j]
            nxt[going] = (j + 1) % self.capacity
        return reward.astype(np.float32), discount.astype(np.float32), nxt

    # -- checkpointing --------------------------------------------------------------------------

    def save(self, path):
        """Writes the buffer to one uncompressed .npz file, atomically (`mjland.files.atomic_write`).

        Only the written prefix of the ring is saved until it has wrapped. Uncompressed because zlib
        level 1 packs the frames only 2.8x at about 15 MB/s on the 2-core CPU: 90 s per checkpoint of a
        full 1.3 GB replay.

        Args:
            path: destination file name (used as given; no suffix is added).
        """
        path = os.fspath(path)
        arrays = {name: getattr(self, "_" + name)[:self._size] for name in _RING_FIELDS}
        meta = {"magic": np.array(_MAGIC), "version": np.array(_VERSION),
                "capacity": np.array(self.capacity), "image_shape": np.array(self.image_shape),
                "action_dim": np.array(self.action_dim), "state_dim": np.array(self.state_dim),
                "label_dim": np.array(self.label_dim), "sensor_dim": np.array(self.sensor_dim),
                "pos": np.array(self._pos), "open": np.array(self._open), "size": np.array(self._size)}
        with atomic_write(path) as f:   # a file object, so np.savez adds no .npz suffix
            np.savez(f, **meta, **arrays)

    @classmethod
    def load(cls, path, memory_fraction=0.8):
        """Restores a buffer written by save().

        Arrays are read straight into the new buffer, so loading needs no second copy in memory.

        Args:
            path: the file written by save().
            memory_fraction: as in the constructor.
        """
        path = os.fspath(path)
        try:
            with zipfile.ZipFile(path) as archive:
                return cls._from_archive(archive, memory_fraction)
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as error:
            raise ValueError(f"cannot load replay file {path!r}: {error}") from error

    @classmethod
    def _from_archive(cls, archive, memory_fraction):
        """Builds a buffer from an open save() archive, checking that its parts fit together."""
        if "magic.npy" not in archive.namelist() or str(_read_small(archive, "magic")) != _MAGIC:
            raise ValueError("not an ImageReplay file")
        version = int(_read_small(archive, "version"))
        if version not in _READABLE_VERSIONS:
            raise ValueError(f"format version {version} (this mjland reads versions {_READABLE_VERSIONS})")
        meta = {name: _read_small(archive, name) for name in _META_FIELDS if (version, name) != (2, "sensor_dim")}
        meta.setdefault("sensor_dim", 0)
        buffer = cls(int(meta["capacity"]), tuple(meta["image_shape"]), int(meta["action_dim"]),
                     int(meta["state_dim"]), int(meta["label_dim"]), int(meta["sensor_dim"]), memory_fraction)
        size, pos = int(meta["size"]), int(meta["pos"])
        if not 0 <= size <= buffer.capacity or not 0 <= pos < buffer.capacity:
            raise ValueError(f"inconsistent pointers: size {size}, pos {pos}, capacity {buffer.capacity}")
        for name in _RING_FIELDS:
            if (version, name) == (2, "sensors"):
                continue
            with archive.open(name + ".npy") as f:
                _read_into(f, getattr(buffer, "_" + name)[:size], name)
        buffer._pos, buffer._open, buffer._size = pos, bool(meta["open"]), size
        return buffer


def _read_small(archive, name):
    """Reads one small array (metadata) from a .npz archive."""
    with archive.open(name + ".npy") as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def _read_into(f, target, name):
    """Reads one .npy member into the C-contiguous array target, checking shape and dtype.

    Args:
        f: the open archive member.
        target: where the data goes (a prefix of a ring array).
        name: the array's name, for error messages.
    """
    version = np.lib.format.read_magic(f)
    shape, fortran_order, dtype = _HEADER_READERS[version](f)
    if shape != target.shape or dtype != target.dtype or fortran_order:
        raise ValueError(f"array {name!r} has shape {shape} and dtype {dtype}, "
                         f"expected {target.shape} {target.dtype}")
    view = memoryview(target.reshape(-1).view(np.uint8))
    done = 0
    while done < view.nbytes:
        n = f.readinto(view[done:])
        if not n:
            raise ValueError(f"array {name!r} is truncated")
        done += n
    if f.read(1):
        raise ValueError(f"array {name!r} has trailing data")
