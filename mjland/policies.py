"""Policies behind one call: `load_policy(spec, env)` returns `policy(timestep) -> action`."""

import os

import numpy as np

POLICIES = ("autopilot", "zero", "random")


def load_policy(spec: str, env, seed: int = 0):
    """Returns a callable policy for `env`.

    Args:
      spec: 'autopilot' (the scripted state-feedback controller of `mjland.autopilot`), 'zero' (every
        command 0: surfaces neutral, engine off), 'random' (uniform within the action bounds), or the
        path of a `policy.pt` written by `train.py` (an actor on the camera images, and on the onboard
        sensors when its preset reads them).
      env: the environment the policy will fly (a `mjland.load` environment with what the policy
        reads: `observations(spec)`).
      seed: seeds the 'random' policy.
    """
    spec_bounds = env.action_spec()
    if spec == "autopilot":
        from mjland.autopilot import Autopilot   # lazily: `python -m mjland.autopilot` runs it as __main__
        return Autopilot(env)
    if spec == "zero":
        return lambda timestep: np.zeros(spec_bounds.shape)
    if spec == "random":
        rng = np.random.default_rng(seed)
        return lambda timestep: rng.uniform(spec_bounds.minimum, spec_bounds.maximum)
    if spec.endswith(".pt") or os.path.sep in spec:
        from mjland.agent.policy import ActorPolicy
        return ActorPolicy(spec, env)
    raise ValueError(f"Unknown policy {spec!r}; valid: {', '.join(POLICIES)} or the path of a policy.pt")


def observations(spec: str) -> dict:
    """The `mjland.load` options of what the policy `spec` reads beside the image: the autopilot the
    state, an actor whose preset reads the onboard sensors those (its policy file says so)."""
    if spec.endswith(".pt") or os.path.sep in spec:
        if not os.path.isfile(spec):   # before torch loads: a mistyped path is answered at once
            raise FileNotFoundError(f"{spec}: no such file")
        from mjland.agent.checkpoint import load_policy_file
        return dict(sensors=load_policy_file(spec)["config"].actor_sensors)
    return dict(state=spec == "autopilot")
