"""The dm_control interactive viewer flying a policy: `python -m mjland.viewer --task T --policy P`.

It needs a display (GLFW). Headless, it says so and points to `python -m mjland.video`, which
renders the same episode to a video offscreen.
"""

import os
import sys

from absl import flags

from mjland import cli   # with a display, MuJoCo's default GL backend is the viewer's (GLFW)

HEADLESS_MESSAGE = ("mjland.viewer needs a display (DISPLAY or WAYLAND_DISPLAY is not set). On a headless "
                    "machine render the episode to a video instead:\n"
                    "  python -m mjland.video --task {task} --policy {policy} --out landing.mp4")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    options = flags.FLAGS
    weather = cli.weather_from_flags()
    if not has_display():
        sys.stderr.write(HEADLESS_MESSAGE.format(task=options.task, policy=options.policy) + "\n")
        return 2
    os.environ.setdefault("MUJOCO_GL", "glfw")   # the viewer draws in a window
    import mjland
    from dm_control import viewer
    from mjland.policies import observations
    env = mjland.load(options.task, seed=options.seed, weather=weather, **observations(options.policy))
    viewer.launch(env, policy=mjland.load_policy(options.policy, env, seed=options.seed))
    return 0


if __name__ == "__main__":
    flags.DEFINE_string("task", "land_case1", "Task name.")
    flags.DEFINE_string("policy", "autopilot", "policy.pt path, autopilot, zero or random.")
    flags.DEFINE_integer("seed", 0, "Seed of the start draws and turbulence.")
    cli.define_weather_flags()
    cli.run(main)
