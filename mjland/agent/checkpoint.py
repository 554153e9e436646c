"""Atomic files: training checkpoints and the small `policy.pt` a finished run exports.

A file is written to `<path>.tmp`, flushed to disk and renamed over `<path>`, so a kill at any
moment leaves either the previous file or the new one, never half of one.
"""

import dataclasses
import os

import numpy as np
import torch

from mjland.agent.config import from_saved

CHECKPOINT_FORMAT = "mjland-checkpoint-1"
POLICY_FORMAT = "mjland-policy-1"


def atomic_torch_save(obj, path: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _load(path: str, expected_format: str) -> dict:
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:
        raise ValueError(f"{path}: not a readable {expected_format} file ({type(error).__name__}: {error})") from error
    if not isinstance(obj, dict) or obj.get("format") != expected_format:
        found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        raise ValueError(f"{path}: expected a {expected_format} file, found {found!r}")
    return obj


def load_checkpoint(path: str) -> dict:
    """The checkpoint dict, or ValueError naming the file and what is wrong with it."""
    return _load(path, CHECKPOINT_FORMAT)


def save_policy(path: str, agent, task: str, step: int = None, evaluation: dict = None) -> None:
    """Writes the deployed actor (the weight average when the agent keeps one) and what is needed to
    rebuild it (a few hundred KB), with the env step it was taken at and the evaluation that chose
    it, when given."""
    atomic_torch_save(dict(format=POLICY_FORMAT, task=task, config=dataclasses.asdict(agent.config),
                           step=step, evaluation=evaluation,
                           minimum=agent.minimum, maximum=agent.maximum,
                           actor={k: v.cpu() for k, v in agent.deployed_actor.state_dict().items()}), path)


def check_action_bounds(path: str, policy: dict, minimum, maximum) -> None:
    """ValueError naming the file when the policy's action bounds are not `minimum`..`maximum`."""
    if not (np.allclose(minimum, policy["minimum"]) and np.allclose(maximum, policy["maximum"])):
        raise ValueError(f"{path}: action bounds {policy['minimum']}..{policy['maximum']} do not match the "
                         f"environment's {minimum}..{maximum}")


def load_policy_file(path: str) -> dict:
    """The policy dict with `config` as a `Config`, or ValueError naming the file and the mismatch."""
    policy = _load(path, POLICY_FORMAT)
    try:
        policy["config"] = from_saved(policy["config"])
    except ValueError as error:
        raise ValueError(f"{path}: policy {error}") from error
    return policy
