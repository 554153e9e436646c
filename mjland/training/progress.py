"""What a training run tells the person running it, on stderr.

Interactive (a terminal): a tqdm bar with elapsed time, ETA, env steps/s and updates/s of the last
interval and the last validation. Redirected to a file: the same numbers as a plain line every
`LOG_EVERY_S` seconds, no carriage-return redraws, the ETA from the loop's average rate since it began
(its validations included, as the remaining steps will have theirs), or the wall budget's time left
when that ends the run first (the bar then shows the budget left beside its own ETA). In both, a line
when each warm-start phase begins and ends, one line per validation and, at the end, the run's result
file.
Inside a phase (a DAgger round flies env steps between its cloning updates) no rate or ETA is shown:
they would be the phase's, not the training loop's; the rates start afresh when the phase ends. The
rates leave a validation's time out: they are the training loop's speed.
"""

import sys
import time

from tqdm import tqdm

LOG_EVERY_S = 60.0


def duration(seconds: float) -> str:
    """`seconds` as 45s, 12m05s or 3h02m."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def validation_text(scalars: dict) -> str:
    """A validation's result in a few words: landed share and mean lateral error."""
    lateral = scalars.get("eval/lateral_error")
    return (f"landed {scalars['eval/success_rate']:.0%}, lateral error "
            f"{'-' if lateral is None else f'{lateral:.2f} m'}, return {scalars['eval/return']:.1f}")


class Progress:
    """Reports a run's progress.

    Args:
      total_steps: the run's env steps.
      stream: where to write (default stderr).
      interactive: a live bar (default: when `stream` is a terminal).
      wall_budget_s: the run's wall budget (it stops at the first episode end past it), or None.
    """

    def __init__(self, total_steps: int, stream=None, interactive: bool = None, wall_budget_s: float = None):
        self.stream = stream or sys.stderr
        self.interactive = self.stream.isatty() if interactive is None else interactive
        self.total = total_steps
        self.wall_budget_s = wall_budget_s
        self._bar = None
        self._last = None          # (time, step, updates) of the last rate sample
        self._began = None         # (time, step) where the loop's average rate starts
        self._rates = (0.0, 0.0)   # env steps/s, updates/s over the last interval
        self._last_line = 0.0
        self._validation = "none yet"
        self._phases = 0           # phases running now

    def say(self, text: str) -> None:
        """One line, above the bar when there is one."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def phase(self, text: str):
        """A context that prints `text` when it begins and how long it took when it ends."""
        return _Phase(self, text)

    def start(self, step: int, updates: int) -> None:
        """The training loop starts (or resumes) at env step `step`."""
        self._last, self._began = (time.time(), step, updates), (time.time(), step)
        self._last_line = time.time()
        if self.interactive:
            self._bar = tqdm(total=self.total, initial=step, unit="step", file=self.stream, dynamic_ncols=True,
                             bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]{postfix}")

    def update(self, step: int, updates: int, wall: float) -> None:
        """After a training episode."""
        now = time.time()
        if self._phases or self._last is None:   # a warm-start phase: its rate would predict nothing
            self._last, self._rates, self._began = (now, step, updates), (0.0, 0.0), (now, step)
            if self._bar is not None:
                self._bar.update(min(step, self.total) - self._bar.n)
                self._bar.set_postfix_str("warm start", refresh=False)
            return
        then, last_step, last_updates = self._last
        if now - then >= 5.0 or self._rates == (0.0, 0.0):
            span = max(now - then, 1e-9)
            self._rates = ((step - last_step) / span, (updates - last_updates) / span)
            self._last = (now, step, updates)
        steps_per_s, updates_per_s = self._rates
        budget_left = None if self.wall_budget_s is None else max(self.wall_budget_s - wall, 0.0)
        if self._bar is not None:
            self._bar.update(min(step, self.total) - self._bar.n)
            self._bar.set_postfix_str(f"{steps_per_s:.0f} steps/s, {updates_per_s:.0f} updates/s, "
                                      + ("" if budget_left is None else f"wall budget left {duration(budget_left)}, ")
                                      + f"last validation: {self._validation}", refresh=False)
        elif now - self._last_line >= LOG_EVERY_S:
            self._last_line = now
            began, began_step = self._began
            eta = (self.total - step) * (now - began) / (step - began_step) if step > began_step else float("inf")
            if budget_left is not None and budget_left < eta:
                eta_text = f"{duration(budget_left)} (the wall budget)"
            else:
                eta_text = duration(eta) if eta != float("inf") else "?"
            self.say(f"[{duration(wall)}] step {step}/{self.total} ({step / self.total:.0%}), "
                     f"{steps_per_s:.0f} steps/s, {updates_per_s:.0f} updates/s, "
                     f"ETA {eta_text}; last validation: {self._validation}")

    def resumed(self, best: str) -> None:
        """The run resumes with validations behind it: until its next one, the line shows the best."""
        self._validation = f"{best} (the best before the resume)"

    def pause(self):
        """A context (a validation) whose time the rates leave out; the ETA's average keeps it."""
        return _Pause(self)

    def validation(self, step: int, wall: float, scalars: dict, best: bool) -> None:
        self._validation = validation_text(scalars)
        self.say(f"[{duration(wall)}] validation at step {step}: {self._validation}"
                 + ("  (best so far: written to policy.pt)" if best else ""))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class _Pause:
    def __init__(self, progress: Progress):
        self.progress = progress

    def __enter__(self):
        self.started = time.time()
        return self

    def __exit__(self, kind, value, traceback):
        if self.progress._last is not None:     # the interval resumes as if the pause had not been
            then, step, updates = self.progress._last
            self.progress._last = (then + time.time() - self.started, step, updates)
        return False


class _Phase:
    def __init__(self, progress: Progress, text: str):
        self.progress, self.text = progress, text

    def __enter__(self):
        self.started = time.time()
        self.progress._phases += 1
        self.progress.say(f"{self.text} ...")
        return self

    def __exit__(self, kind, value, traceback):
        self.progress._phases -= 1
        self.progress._last = None   # the loop's rates start afresh at its next episode
        if kind is None:
            self.progress.say(f"{self.text}: done in {duration(time.time() - self.started)}")
        return False
