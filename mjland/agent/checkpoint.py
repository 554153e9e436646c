"""Training checkpoints and the small `policy.pt` a run exports: written atomically, read safely.

Both files hold only tensors and plain data (dicts, lists, tuples, str, int, float, bool, None), and are
read with `torch.load(weights_only=True)`: loading a file never runs code from it, so a policy
downloaded from anywhere can be evaluated. A file that needs more (an arbitrary pickle) is refused with
a `ValueError` naming it. Writes go through `mjland.files.atomic_write`: a kill leaves the previous file
or the new one.
"""

import dataclasses
import os
import pickle

import numpy as np
import torch

from mjland.agent.config import from_saved
from mjland.files import atomic_write

CHECKPOINT_FORMAT = "mjland-checkpoint-2"
POLICY_FORMAT = "mjland-policy-2"
CHECKPOINT_KEYS = ("format", "agent", "step", "episodes", "wall", "recent", "rng", "torch_rng", "env_rng",
                   "next_eval", "next_checkpoint", "best_validation", "replay_file", "config")
POLICY_KEYS = ("format", "task", "config", "minimum", "maximum", "actor")


def plain(obj):
    """`obj` with numpy arrays and scalars turned into lists and Python numbers (exactly: float32 and
    float64 values are Python floats), so that `torch.load(weights_only=True)` reads it."""
    if isinstance(obj, dict):
        return {key: plain(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(plain(value) for value in obj)
    if isinstance(obj, (np.ndarray, np.generic)):
        return obj.tolist()
    return obj


def atomic_torch_save(obj, path: str) -> None:
    with atomic_write(path) as f:
        torch.save(plain(obj), f)


def _load(path: str, expected_format: str, keys: tuple) -> dict:
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise ValueError(f"{path}: refused: it holds Python objects beyond tensors and plain data, which "
                         f"loading would have to run as code (not a {expected_format} file; an older mjland "
                         f"file or a crafted one): {str(error).splitlines()[0]}") from None
    except Exception as error:
        raise ValueError(f"{path}: not a readable {expected_format} file ({type(error).__name__}: {error})") from None
    if not isinstance(obj, dict) or obj.get("format") != expected_format:
        found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        raise ValueError(f"{path}: expected a {expected_format} file, found {found!r}")
    missing = [key for key in keys if key not in obj]
    if missing:
        raise ValueError(f"{path}: {expected_format} file without {missing}")
    return obj


def load_checkpoint(path: str) -> dict:
    """The checkpoint dict, or ValueError naming the file and what is wrong with it."""
    return _load(path, CHECKPOINT_FORMAT, CHECKPOINT_KEYS)


def save_policy(path: str, agent, task: str, step: int = None, evaluation: dict = None, actor: dict = None) -> None:
    """Writes the deployed actor (the weight average when the agent keeps one) and what is needed to
    rebuild it (a few hundred KB), with the env step it was taken at and the evaluation that chose
    it, when given.

    Args:
      actor: the weights to write, a copy of the deployed actor's taken earlier (default: its weights now).
    """
    actor = agent.deployed_actor.state_dict() if actor is None else actor
    atomic_torch_save(dict(format=POLICY_FORMAT, task=task, config=dataclasses.asdict(agent.config),
                           step=step, evaluation=evaluation, minimum=agent.minimum, maximum=agent.maximum,
                           actor={k: v.cpu() for k, v in actor.items()}), path)


def check_action_bounds(path: str, policy: dict, minimum, maximum) -> None:
    """ValueError naming the file when the policy's action bounds are not `minimum`..`maximum`."""
    theirs = np.asarray(policy["minimum"], dtype=float), np.asarray(policy["maximum"], dtype=float)
    if theirs[0].shape != np.shape(minimum) or not (np.allclose(minimum, theirs[0]) and np.allclose(maximum, theirs[1])):
        raise ValueError(f"{path}: action bounds {policy['minimum']}..{policy['maximum']} do not match the "
                         f"environment's {minimum}..{maximum}")


def load_policy_file(path: str) -> dict:
    """The policy dict with `config` as a `Config` and the bounds as arrays, or ValueError naming the file
    and what is wrong with it."""
    policy = _load(path, POLICY_FORMAT, POLICY_KEYS)
    try:
        policy["config"] = from_saved(policy["config"])
    except ValueError as error:
        raise ValueError(f"{path}: policy {error}") from None
    policy["minimum"], policy["maximum"] = (np.asarray(policy[k], dtype=np.float32) for k in ("minimum", "maximum"))
    return policy
