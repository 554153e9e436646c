"""A trained actor behind the common policy call: `policy(timestep) -> action`."""

import numpy as np
import torch

from mjland.agent.checkpoint import check_action_bounds, load_policy_file
from mjland.agent.ddpg import build_actor
from mjland.agent.frames import FrameStack


def load_actor(path: str, minimum, maximum):
    """(actor in eval mode, policy dict) of a `policy.pt`, or ValueError naming the file when its action
    bounds are not `minimum`..`maximum` or its weights do not fit its config."""
    policy = load_policy_file(path)
    check_action_bounds(path, policy, minimum, maximum)
    actor = build_actor(policy["config"], policy["minimum"], policy["maximum"])
    try:
        actor.load_state_dict(policy["actor"])
    except RuntimeError as error:
        raise ValueError(f"{path}: actor weights do not match its config: {error}") from error
    return actor.eval(), policy


class ActorPolicy:
    """The image-only actor of a `policy.pt`, noise-free."""

    def __init__(self, path: str, env):
        spec = env.action_spec()
        self.actor, policy = load_actor(path, spec.minimum, spec.maximum)
        self.task = policy["task"]
        self.frames = FrameStack(policy["config"].frame_stack)

    def __call__(self, timestep) -> np.ndarray:
        with torch.no_grad():
            return self.actor(torch.as_tensor(self.frames(timestep)[None]))[0].numpy()
