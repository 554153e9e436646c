"""Policies behind one call: `load_policy(spec, env)` returns `policy(timestep) -> action`."""

import os

POLICIES = ("autopilot",)


def load_policy(spec: str, env):
    """Returns a callable policy for `env`.

    Args:
      spec: 'autopilot' (the scripted state-feedback controller of `mjland.autopilot`) or the
        path of a `policy.pt` written by `train.py` (an image-only actor).
      env: the environment the policy will fly (a `mjland.load` environment).
    """
    if spec == "autopilot":
        from mjland.autopilot import Autopilot   # lazily: `python -m mjland.autopilot` runs it as __main__
        return Autopilot(env)
    if spec.endswith(".pt") or os.path.sep in spec:
        from mjland.agent.policy import ActorPolicy
        return ActorPolicy(spec, env)
    raise ValueError(f"Unknown policy {spec!r}; valid: {', '.join(POLICIES)} or the path of a policy.pt")
