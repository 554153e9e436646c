"""Frame stacking: the actor's view of the last few camera images, so that it can see rates
(sink, drift, roll rate) that one image does not hold."""

import numpy as np


class FrameStack:
    """The last `frames` images of an episode as one (H, W, frames * C) array, oldest first.

    At an episode's start the first image stands in for the ones before it, as
    `ImageReplay.sample(..., frame_stack=k)` stacks them.
    """

    def __init__(self, frames: int):
        if frames < 1:
            raise ValueError(f"frame_stack must be at least 1, got {frames}")
        self.frames = frames
        self._stack = None

    def __call__(self, timestep) -> np.ndarray:
        """The stack after this timestep's image (restarted at a first timestep)."""
        image = timestep.observation["image"]
        if timestep.first() or self._stack is None:
            self._stack = np.concatenate([image] * self.frames, axis=-1)
        else:
            self._stack = np.concatenate([self._stack[..., image.shape[-1]:], image], axis=-1)
        return self._stack
