"""Probes of what a run directory promises, on short real runs: a table of held / broken.

    python -m experiments.reliability                      # every probe (a few minutes on 2 cores)
    python -m experiments.reliability --probes lock,corruption --workdir /tmp/probes

Each probe runs `train.py` (tiny networks, a few hundred env steps, one torch thread) in its own
directory under --workdir and checks one promise:
  kill:       kill -9 at random moments, then --resume: the final actor and every checkpoint tensor
              are bit-identical to an uninterrupted run's;
  leftovers:  killed before its first checkpoint, a fresh start removes the leftovers and a --resume
              says there is nothing to resume;
  corruption: a truncated checkpoint, replay, demonstration or flags file, or a truncated policy:
              one-line error naming the file, exit status 2, no file changed;
  lock:       a second process on the same directory is refused by the first one's PID and the first
              finishes with its metrics written once;
  full_disk:  a run on a small tmpfs (needs root to mount one; skipped otherwise) stops with an error
              that says the disk is full, leaves no .tmp file, and the previous checkpoint loads.
"""

import glob
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import torch
from absl import flags

from mjland import cli
from mjland.agent import checkpoint as ckpt

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_RUN = ["--task", "land_case1", "--agent", "fast", "--steps", "400", "--eval_every", "200", "--eval_episodes", "1",
            "--checkpoint_every", "100", "--conv_channels", "4,4,4", "--downsample", "2", "--actor_hidden", "32",
            "--critic_hidden", "32", "--batch_size", "16", "--replay_capacity", "3000", "--demo_episodes", "1",
            "--bc_pretrain_updates", "3", "--noperturb", "--threads", "1"]
PROBES = ("kill", "leftovers", "corruption", "lock", "full_disk")


def train(logdir: str, *extra, wait: bool = True):
    """`python train.py` of the tiny run in `logdir`; the finished process, or the running one."""
    command = [sys.executable, os.path.join(ROOT, "train.py"), *TINY_RUN, "--logdir", logdir, *extra]
    environment = dict(os.environ, OMP_NUM_THREADS="1")
    if wait:
        return subprocess.run(command, capture_output=True, text=True, env=environment, timeout=1800)
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=environment)


def tensors(path: str) -> dict:
    """Every tensor of a policy or checkpoint file, by its key path."""
    found = {}

    def walk(prefix, obj):
        if isinstance(obj, torch.Tensor):
            found[prefix] = obj
        elif isinstance(obj, dict):
            for key, value in obj.items():
                walk(f"{prefix}/{key}", value)
        elif isinstance(obj, (list, tuple)):
            for i, value in enumerate(obj):
                walk(f"{prefix}/{i}", value)
    walk("", torch.load(path, map_location="cpu", weights_only=True))
    return found


def same_tensors(a: str, b: str) -> bool:
    first, second = tensors(a), tensors(b)
    return first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)


def one_line_error(result, needle: str, after_progress: bool = False) -> bool:
    """Exit status 2 and one error line naming `needle`: the whole of stderr, or with `after_progress` its
    last line (a run that fails mid-way has printed its progress before)."""
    lines = result.stderr.strip().splitlines()
    error = lines[-1:] if after_progress else lines
    return (result.returncode == 2 and len(error) == 1 and error[0].startswith("error: ") and needle in error[0]
            and "Traceback" not in result.stderr)


def reference(workdir: str) -> str:
    path = os.path.join(workdir, "reference")
    if not os.path.exists(os.path.join(path, "policy_last.pt")):
        shutil.rmtree(path, ignore_errors=True)
        result = train(path)
        if result.returncode != 0:
            raise RuntimeError(f"the reference run failed: {result.stderr[-2000:]}")
    return path


def probe_kill(workdir: str, rng: random.Random) -> tuple:
    ref = reference(workdir)
    run = os.path.join(workdir, "killed")
    shutil.rmtree(run, ignore_errors=True)
    kills = 0
    for _ in range(3):
        process = train(run, *(["--resume"] if os.path.exists(os.path.join(run, "checkpoint.pt")) else []), wait=False)
        time.sleep(rng.uniform(8.0, 25.0))
        if process.poll() is None:
            process.send_signal(signal.SIGKILL)
            kills += 1
        process.wait()
    while True:   # resume (or start) until the run is done
        resume = ["--resume"] if os.path.exists(os.path.join(run, "checkpoint.pt")) else []
        result = train(run, *resume)
        if result.returncode != 0:
            return False, f"resume failed: {result.stderr.strip()[-300:]}"
        if os.path.exists(os.path.join(run, "policy_last.pt")):
            break
    held = same_tensors(os.path.join(ref, "policy_last.pt"), os.path.join(run, "policy_last.pt")) and \
        same_tensors(os.path.join(ref, "checkpoint.pt"), os.path.join(run, "checkpoint.pt"))
    return held, f"{kills} kill -9, then resumed: final actor and checkpoint tensors " + (
        "bit-identical to the uninterrupted run" if held else "DIFFER from the uninterrupted run")


def probe_leftovers(workdir: str, rng: random.Random) -> tuple:
    run = os.path.join(workdir, "leftovers")
    shutil.rmtree(run, ignore_errors=True)
    process = train(run, "--checkpoint_every", "100000", wait=False)
    while process.poll() is None and not glob.glob(os.path.join(run, "metrics.csv")):
        time.sleep(0.5)
    time.sleep(rng.uniform(2.0, 6.0))
    process.send_signal(signal.SIGKILL)
    process.wait()
    resumed = train(run, "--resume")
    if not one_line_error(resumed, "start it again without --resume"):
        return False, f"--resume over leftovers: {resumed.stderr.strip()[-300:]}"
    fresh = train(run, "--steps", "100", "--demo_episodes", "2")
    names = os.listdir(run)
    held = (fresh.returncode == 0 and len([n for n in names if n.startswith("events.")]) == 1
            and not [n for n in names if n.endswith(".tmp")] and "policy.pt" in names)
    return held, "killed before the first checkpoint: --resume refused with a hint; a fresh start cleaned up"


def probe_corruption(workdir: str, rng: random.Random) -> tuple:
    ref = reference(workdir)
    failures = []
    for name in ("checkpoint.pt", "demos.npz", "flags.json", "replay"):
        run = os.path.join(workdir, f"corrupt-{name}")
        shutil.rmtree(run, ignore_errors=True)
        shutil.copytree(ref, run)
        os.remove(os.path.join(run, "run.lock"))
        target = glob.glob(os.path.join(run, "replay-*.npz"))[0] if name == "replay" else os.path.join(run, name)
        data = open(target, "rb").read()
        open(target, "wb").write(data[:rng.randint(1, max(2, len(data) // 2))])
        before = {p: open(os.path.join(run, p), "rb").read() for p in os.listdir(run) if p != "run.lock"}
        result = train(run, "--resume", "--steps", "800")
        after = {p: open(os.path.join(run, p), "rb").read() for p in os.listdir(run) if p != "run.lock"}
        if not one_line_error(result, os.path.basename(target)) or before != after:
            failures.append(f"{name}: {result.stderr.strip()[-200:]}")
    policy = os.path.join(workdir, "truncated-policy.pt")
    data = open(os.path.join(ref, "policy.pt"), "rb").read()
    open(policy, "wb").write(data[:len(data) // 3])
    result = subprocess.run([sys.executable, "-m", "mjland.evaluate", "--policy", policy, "--episodes", "1"],
                            capture_output=True, text=True, timeout=600)
    if not one_line_error(result, "truncated-policy.pt"):
        failures.append(f"policy: {result.stderr.strip()[-200:]}")
    return not failures, "; ".join(failures) or ("truncated checkpoint, demos, flags, replay, policy: one-line "
                                                 "errors naming the file, no file changed")


def probe_lock(workdir: str, rng: random.Random) -> tuple:
    run = os.path.join(workdir, "locked")
    shutil.rmtree(run, ignore_errors=True)
    first = train(run, "--steps", "200", wait=False)
    while first.poll() is None and not os.path.exists(os.path.join(run, "flags.json")):
        time.sleep(0.2)
    # Held (stopped, not exited) while the second process starts: the lock is that of a live process
    # however long the second one takes, and the first one's run can be short.
    first.send_signal(signal.SIGSTOP)
    try:
        second = train(run, "--seed", "1")
    finally:
        first.send_signal(signal.SIGCONT)
    first.wait()
    refused = one_line_error(second, f"(PID {first.pid})")
    with open(os.path.join(run, "metrics.csv")) as f:
        rows = f.read().splitlines()[1:]
    held = refused and first.returncode == 0 and len(rows) == len(set(rows))
    return held, f"second process {'refused by the first one PID' if refused else 'NOT refused'}; first finished " \
                 f"with exit {first.returncode}, {len(rows)} metric rows, each once"


def probe_full_disk(workdir: str, rng: random.Random) -> tuple:
    mount = tempfile.mkdtemp(dir=workdir, prefix="tmpfs-")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=12m", "tmpfs", mount], capture_output=True).returncode:
        os.rmdir(mount)
        return None, "skipped: mounting a small tmpfs needs root"
    try:
        run = os.path.join(mount, "run")
        result = train(run, "--steps", "2000", "--checkpoint_every", "100")
        leftovers = glob.glob(os.path.join(run, "*.tmp"))
        loadable = True
        if os.path.exists(os.path.join(run, "checkpoint.pt")):
            try:
                ckpt.load_checkpoint(os.path.join(run, "checkpoint.pt"))
            except ValueError:
                loadable = False
        held = one_line_error(result, "the disk is full", after_progress=True) and not leftovers and loadable
        return held, f"exit {result.returncode}: {result.stderr.strip()[-160:]}; .tmp left: {len(leftovers)}"
    finally:
        subprocess.run(["umount", mount], capture_output=True)
        shutil.rmtree(mount, ignore_errors=True)


def run_probes(names, workdir: str, seed: int = 0) -> list:
    """[(probe, held True/False/None for skipped, what was seen)]."""
    unknown = sorted(set(names) - set(PROBES))
    if unknown:
        raise ValueError(f"unknown probes {unknown}; valid: {', '.join(PROBES)}")
    os.makedirs(workdir, exist_ok=True)
    rng = random.Random(seed)
    return [(name, *globals()[f"probe_{name}"](workdir, rng)) for name in names]


def table(rows: list) -> str:
    lines = ["| probe | result | what was seen |", "|---|---|---|"]
    for name, held, seen in rows:
        lines.append(f"| {name} | {'held' if held else 'skipped' if held is None else 'BROKEN'} | {seen} |")
    return "\n".join(lines)


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    options = flags.FLAGS
    workdir = options.workdir or tempfile.mkdtemp(prefix="mjland-reliability-")
    rows = run_probes(options.probes, workdir, options.seed)
    print(table(rows))
    return 1 if any(held is False for _, held, _ in rows) else 0


if __name__ == "__main__":
    flags.DEFINE_list("probes", list(PROBES), f"Probes to run: {', '.join(PROBES)}.")
    flags.DEFINE_string("workdir", None, "Where the probe runs go (default: a new temporary directory).")
    flags.DEFINE_integer("seed", 0, "Seed of the kill moments and truncation points.")
    cli.run(main)
