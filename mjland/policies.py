"""Policies behind one call: `load_policy(spec, env)` returns `policy(timestep) -> action`."""

POLICIES = ("autopilot",)


def load_policy(spec: str, env):
    """Returns a callable policy for `env`.

    Args:
      spec: a policy name, one of POLICIES ('autopilot': the scripted
        state-feedback landing controller of `mjland.autopilot`).
      env: the environment the policy will fly (a `mjland.load` environment).
    """
    if spec == "autopilot":
        from mjland.autopilot import Autopilot   # lazily: `python -m mjland.autopilot` runs it as __main__
        return Autopilot(env)
    raise ValueError(f"Unknown policy {spec!r}; valid: {', '.join(POLICIES)}")
