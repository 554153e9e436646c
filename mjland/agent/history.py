"""The actor's view of the recent past: the last few camera images (and onboard sensor readings),
a few control steps apart, so that it can see rates (sink, drift, roll rate) that one image does not
hold."""

import collections

import numpy as np


class History:
    """The last `length` observations of an episode, `stride` control steps apart, oldest first.

    Calling it with each timestep returns (images, sensors): the images as one (H, W, length * C)
    uint8 array, and with `sensors` the readings as one (length * 7,) float32 array (else None).
    At an episode's start its first observation stands in for the ones before it, as
    `ImageReplay.sample(..., frame_stack=length, stride=stride)` stacks them.

    Args:
      length: the observations kept (the config's `frame_stack`), at least 1.
      stride: control steps between two of them (`history_stride`), at least 1.
      sensors: also keep `observation["sensors"]` (`actor_sensors`).
    """

    def __init__(self, length: int, stride: int = 1, sensors: bool = False):
        if length < 1 or stride < 1:
            raise ValueError(f"a history needs length and stride of at least 1, got {length} and {stride}")
        self.length, self.stride, self.sensors = length, stride, sensors
        self._recent = collections.deque(maxlen=(length - 1) * stride + 1)   # newest last

    @classmethod
    def of(cls, config) -> "History":
        """The history an `mjland.agent.config.Config`'s actor reads."""
        return cls(config.frame_stack, config.history_stride, config.actor_sensors)

    def __call__(self, timestep) -> tuple:
        """The history after this timestep's observation (restarted at a first timestep)."""
        observation = timestep.observation
        if self.sensors and "sensors" not in observation:
            raise ValueError("this actor reads the onboard sensors, but the environment does not observe them: "
                             "make it with mjland.load(..., sensors=True)")
        entry = (observation["image"], observation["sensors"] if self.sensors else None)
        if timestep.first() or not self._recent:
            self._recent.extend([entry] * self._recent.maxlen)
        else:
            self._recent.append(entry)
        kept = list(self._recent)[::-1][::self.stride][::-1]   # every stride-th back from the newest
        images = np.concatenate([image for image, _ in kept], axis=-1)
        return images, np.concatenate([reading for _, reading in kept]) if self.sensors else None
