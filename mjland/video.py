"""Replay one episode to a video, a trajectory file and the paper's plots, headless.

    python -m mjland.video --task land_case1 --policy policies/land_case1.pt --out landing.mp4 [--gif]

The episode is flown first, recording the state at every control step; rendering happens afterwards:
a 640x480 chase view (shadows on) beside the agent's own 128x128 grey onboard view (shown 3x), with
time, height, airspeed and lateral error overlaid. Beside the video, named after it:
  <out>.npz                   time, position, velocity, attitude, body rates, air velocity, commands
                              (NaN at the reset row), deflections, throttle, reward, outcome (JSON)
  <out>_trajectory.png        3D trajectory and the x-y plane (paper Figures 10/14/18)
  <out>_states.png            world velocities and body rates against x (Figures 11/15/19)
  <out>_commands.png          the six commands against x (Figures 12/16/20)
  <out>.gif (with --gif)      a small animated GIF for a README (every 4th frame, 1/4 size, 32 colours)
"""

import json
import os

import imageio.v2 as imageio
import numpy as np
from absl import flags
from PIL import Image, ImageDraw

from mjland import cli
from mjland.files import check_writable_file
from mjland.sim import rendering
from mjland.sim.physics import ACTUATORS, SURFACES
from mjland.tasks import flight_state_vector

CHASE = (480, 640)
ONBOARD_SCALE = 3
FPS = 25
GIF_EVERY, GIF_SHRINK = 4, 4   # the GIF keeps every fourth frame at a quarter of the size (a few hundred KB)


def record(env, policy) -> dict:
    """Flies one episode; returns per-step arrays (the first row is the reset state) and the outcome."""
    timestep = env.reset()
    states, physics_states, actions, rewards, times = [], [], [], [], []

    def keep(action, reward):
        states.append(flight_state_vector(env.physics))
        physics_states.append(env.physics.get_state().copy())
        actions.append(action)
        rewards.append(reward)
        times.append(env.physics.time())
    keep(np.full(len(ACTUATORS), np.nan), 0.0)
    while not timestep.last():
        action = np.asarray(policy(timestep), dtype=float)
        timestep = env.step(action)
        keep(action, timestep.reward)
    state = np.array(states)
    return dict(time=np.array(times), position=state[:, 0:3], velocity=state[:, 3:6], attitude=state[:, 6:9],
                body_rates=state[:, 9:12], deflections=state[:, 12:17], throttle=state[:, 17],
                air_velocity=state[:, 18:21],
                commands=np.array(actions), reward=np.array(rewards), physics_state=np.array(physics_states),
                outcome=dict(env.task.outcome))


def _overlay(frame: np.ndarray, lines) -> np.ndarray:
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((8, 8, 250, 14 + 16 * len(lines)), fill=(0, 0, 0))
    for i, line in enumerate(lines):
        draw.text((14, 12 + 16 * i), line, fill=(255, 255, 255))
    return np.asarray(image)


def frames(env, trajectory, chase_size=CHASE, onboard_scale=ONBOARD_SCALE, overlay=True, every=1):
    """Yields the side-by-side video frames, re-rendering each recorded state.

    Args:
      chase_size: (height, width) of the chase view, pixels.
      onboard_scale: integer magnification of the 128x128 onboard view beside it.
      overlay: draw time, height, airspeed and lateral error on the chase view.
      every: render only every `every`-th recorded state, the first included (rendering is the cost).
    """
    physics = env.physics
    chase = rendering.make_renderer(physics.model.ptr, *chase_size, shadows=True)
    onboard = rendering.OnboardCamera(physics)
    try:
        for k in range(0, len(trajectory["physics_state"]), every):
            physics.set_state(trajectory["physics_state"][k])
            physics.forward()
            chase.update_scene(physics.data.ptr, rendering.chase_camera(physics))
            view = chase.render()
            grey = onboard.render()[:, :, 0]
            panel = np.zeros((chase_size[0], grey.shape[0] * onboard_scale + 16, 3), np.uint8)
            big = np.kron(grey, np.ones((onboard_scale, onboard_scale), np.uint8))
            top = (chase_size[0] - big.shape[0]) // 2
            panel[top:top + big.shape[0], 8:8 + big.shape[1]] = big[:, :, None]
            x, y, z = trajectory["position"][k]
            airspeed = float(np.linalg.norm(trajectory["air_velocity"][k]))
            text = [f"t {trajectory['time'][k]:5.2f} s", f"height {z:6.2f} m", f"airspeed {airspeed:5.2f} m/s",
                    f"lateral error {abs(y):5.2f} m"]
            yield np.concatenate([_overlay(view, text) if overlay else view, panel], axis=1)
    finally:
        chase.close()
        onboard.close()


def write_video(env, trajectory, path: str, gif: bool) -> int:
    """Writes the mp4 (and optionally the small GIF); returns the number of video frames."""
    count = 0
    gif_frames = []
    with imageio.get_writer(path, fps=FPS, codec="libx264", quality=7, macro_block_size=8) as writer:
        for frame in frames(env, trajectory):
            writer.append_data(frame)
            if gif and count % GIF_EVERY == 0:
                small = Image.fromarray(frame).resize((frame.shape[1] // GIF_SHRINK, frame.shape[0] // GIF_SHRINK),
                                                      Image.BILINEAR)
                gif_frames.append(small.quantize(32))
            count += 1
    if gif:
        gif_frames[0].save(os.path.splitext(path)[0] + ".gif", save_all=True, append_images=gif_frames[1:],
                           duration=int(1000 * GIF_EVERY / FPS), loop=0, optimize=True)
    return count


def write_plots(trajectory, stem: str) -> list:
    """The paper's figures as PNGs against the x position; returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    x, y, z = trajectory["position"].T
    paths = []

    figure = plt.figure(figsize=(11, 4.5))
    axis = figure.add_subplot(1, 2, 1, projection="3d")
    axis.plot(x, y, z)
    axis.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="3D trajectory")
    axis = figure.add_subplot(1, 2, 2)
    axis.plot(x, y)
    axis.axhline(0, color="grey", lw=0.8)
    axis.set(xlabel="x (m)", ylabel="y (m)", title="x-y plane (runway centreline y = 0)")
    paths.append(_save(figure, f"{stem}_trajectory.png"))

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, name in enumerate(("vx", "vy", "vz")):
        axes[0].plot(x, trajectory["velocity"][:, i], label=name)
    axes[0].set(xlabel="x (m)", ylabel="m/s", title="global linear velocities")
    for i, name in enumerate(("p (roll)", "q (pitch, FLU y)", "r (yaw)")):
        axes[1].plot(x, trajectory["body_rates"][:, i], label=name)
    axes[1].set(xlabel="x (m)", ylabel="rad/s", title="body rates (FLU)")
    for axis in axes:
        axis.legend()
    paths.append(_save(figure, f"{stem}_states.png"))

    figure, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for i, (axis, name) in enumerate(zip(axes.flat, ACTUATORS)):
        axis.plot(x, trajectory["commands"][:, i], label="command")
        if name in SURFACES:
            axis.plot(x, trajectory["deflections"][:, SURFACES.index(name)], label="actual", alpha=0.7)
        else:
            axis.plot(x, trajectory["throttle"], label="actual", alpha=0.7)
        axis.set(title=name, xlabel="x (m)", ylabel="rad" if name in SURFACES else "0..1")
        axis.legend(fontsize=7)
    paths.append(_save(figure, f"{stem}_commands.png"))
    return paths


def _save(figure, path: str) -> str:
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    figure.clear()
    return path


def make_video(task: str, policy_spec: str, out: str, seed: int = 0, gif: bool = False, **options) -> dict:
    """Flies and renders one episode; returns the paths written and the outcome.

    Args:
      task: a task name; policy_spec: as `mjland.load_policy`; seed: the start draw and turbulence.
      out: the video's path (.mp4); the trajectory (.npz), the plots and the GIF go beside it.
      gif: also write a small animated GIF.
      **options: options of `mjland.load` (e.g. weather).
    """
    import mjland
    from mjland.policies import observations
    check_writable_file(out, "--out")
    if not out.endswith(".mp4"):
        raise ValueError(f"--out {out}: the video must be an .mp4 file")
    env = mjland.load(task, seed=seed, **observations(policy_spec), **options)
    trajectory = record(env, mjland.load_policy(policy_spec, env, seed=seed))
    stem = os.path.splitext(out)[0]
    count = write_video(env, trajectory, out, gif)
    arrays = {k: v for k, v in trajectory.items() if k not in ("outcome", "physics_state")}
    np.savez(f"{stem}.npz", **arrays, outcome=json.dumps(trajectory["outcome"]))
    plots = write_plots(trajectory, stem)
    written = [out, f"{stem}.npz", *plots] + ([f"{stem}.gif"] if gif else [])
    return dict(files=written, frames=count, outcome=trajectory["outcome"])


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    options = flags.FLAGS
    result = make_video(options.task, options.policy, options.out, options.seed, options.gif,
                        weather=cli.weather_from_flags())
    print(json.dumps(result["outcome"]))
    for path in result["files"]:
        print(f"wrote {path}")


if __name__ == "__main__":
    flags.DEFINE_string("task", "land_case1", "Task name.")
    flags.DEFINE_string("policy", "autopilot", "policy.pt path, autopilot, zero or random.")
    flags.DEFINE_string("out", "landing.mp4", "Video path (.mp4); the trajectory and plots go beside it.")
    flags.DEFINE_integer("seed", 0, "Seed of the start draw and turbulence.")
    flags.DEFINE_bool("gif", False, "Also write a small animated GIF.")
    cli.define_weather_flags()
    cli.run(main)
