"""A trained actor behind the common policy call: `policy(timestep) -> action`."""

import numpy as np
import torch

from mjland.agent.checkpoint import check_action_bounds, load_policy_file
from mjland.agent.ddpg import build_actor
from mjland.agent.history import History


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
    """The actor of a `policy.pt`, noise-free: on the image history, and the onboard sensors' when its
    config says it reads them (`env` must then observe them: `mjland.load(..., sensors=True)`)."""

    def __init__(self, path: str, env):
        spec = env.action_spec()
        self.actor, policy = load_actor(path, spec.minimum, spec.maximum)
        self.task = policy["task"]
        if policy["config"].actor_sensors and "sensors" not in env.observation_spec():
            raise ValueError(f"{path}: this actor reads the onboard sensors, but the environment does not observe "
                             "them: make it with mjland.load(..., sensors=True)")
        self.history = History.of(policy["config"])

    def __call__(self, timestep) -> np.ndarray:
        images, sensors = self.history(timestep)
        with torch.no_grad():
            inputs = [torch.as_tensor(images[None])] + ([] if sensors is None else [torch.as_tensor(sensors[None])])
            return self.actor(*inputs)[0].numpy()
