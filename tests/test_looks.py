"""Looks: seeded per-episode randomization of what the camera sees, held-out looks, the camera response."""

import dataclasses
import json
import math
import os

import mujoco
import numpy as np
import pytest

import mjland
from mjland.sim import looks, runway
from mjland.sim.physics import asset_path, euler_to_quat
from mjland.tasks import sample_random_start

TRIM_LIKE = np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.25])   # about level trim: the runway stays in view


def _images(env, steps=5):
    """The reset image and those of `steps` fixed-action steps, (steps + 1, 128, 128) uint8."""
    frames = [env.reset().observation["image"][:, :, 0]]
    frames += [env.step(TRIM_LIKE).observation["image"][:, :, 0] for _ in range(steps)]
    return np.stack(frames)


@pytest.fixture(scope="module")
def plain_case1():
    return mjland.load("land_case1", seed=0)


@pytest.fixture(scope="module")
def default_image(plain_case1):
    return plain_case1.reset().observation["image"][:, :, 0].astype(int)


def _first_image(look, task="land_case1", seed=0):
    env = mjland.load(task, look=look, seed=seed)
    image = env.reset().observation["image"][:, :, 0].astype(int)
    env.close()
    return image


# -- the default renders as today, and looks leave the other random streams alone ---------------

def test_default_look_is_pixel_identical_to_no_look(plain_case1):
    """look='default' goes through the looks scene, its edits and the camera response: same pixels."""
    np.testing.assert_array_equal(_images(mjland.load("land_case1", look="default", seed=0)), _images(plain_case1))


def test_default_look_is_pixel_identical_with_the_sky_in_view():
    """Pitched up so the top of the frame shows the sky (the texture a look re-uploads)."""
    frames = []
    for look in (None, "default"):
        env = mjland.load("land_case1", look=look, seed=0)
        env.reset()
        physics = env.physics
        physics.named.data.qpos["techpod"][3:] = euler_to_quat(0.0, math.radians(50), 0.0)   # camera 5 deg up
        physics.forward()
        frames.append(env.task.get_observation(physics)["image"])
    np.testing.assert_array_equal(frames[0], frames[1])
    assert frames[0][:20].mean() > 170     # the sky fills the top rows (grass renders near 120)


def test_looks_do_not_change_the_starts_or_the_gusts():
    def flown(look):
        env = mjland.load("land_random", look=look, seed=11, weather=mjland.Weather(turbulence="light"))
        starts, winds = [], []
        for _ in range(2):
            env.reset()
            starts.append(env.task.start)
            for _ in range(10):
                env.step(TRIM_LIKE)
            winds.append(env.physics.wind)
        return starts, winds, env.physics.position()
    plain, looked = flown(None), flown("random")
    assert plain[0] == looked[0] and plain[1] == looked[1]
    np.testing.assert_array_equal(plain[2], looked[2])
    assert plain[0][0] == sample_random_start(np.random.default_rng(np.random.SeedSequence(11).spawn(2)[0]))


# -- seeds ----------------------------------------------------------------------------------------

def test_a_fixed_seed_gives_the_same_look_and_pixels():
    first, second = (mjland.load("land_random", look="random", seed=4) for _ in range(2))
    np.testing.assert_array_equal(_images(first), _images(second))
    assert first.task.look == second.task.look
    first.reset(), second.reset()          # the next episode draws the same next look
    assert first.task.look == second.task.look


def test_different_seeds_give_different_looks_and_renders():
    """land_case1 starts at the same pose every seed: only the look differs."""
    images, drawn = [], []
    for seed in (0, 1):
        env = mjland.load("land_case1", look="random", seed=seed)
        images.append(env.reset().observation["image"][:, :, 0].astype(int))
        drawn.append(env.task.look)
    assert drawn[0] != drawn[1]
    assert np.abs(images[0] - images[1]).mean() > 5


def test_each_episode_draws_a_new_look_and_resumes_exactly():
    env = mjland.load("land_random", look="random", seed=2)
    env.reset()
    saved, first = env.task.rng_state(), env.task.look
    env.reset()
    second = env.task.look
    assert second != first
    env.task.set_rng_state(saved)
    env.reset()
    assert env.task.look == second


def test_one_renderer_a_fog_each_drawing_its_first_frame_at_the_first_observation(monkeypatch):
    """A renderer's first frame is where llvmpipe compiles its shaders: all are paid at once, none in a
    later episode that first draws that fog. "none" is listed twice in the draws, made once."""
    made, drawn = [], []
    init, render = looks.OnboardCamera.__init__, looks.OnboardCamera.render
    monkeypatch.setattr(looks.OnboardCamera, "__init__",
                        lambda camera, *args, **kwargs: made.append(camera) or init(camera, *args, **kwargs))
    monkeypatch.setattr(looks.OnboardCamera, "render", lambda camera: drawn.append(camera) or render(camera))
    env = mjland.load("land_case1", look="random", seed=0)
    env.reset()
    assert len(made) == len(set(looks.TRAINING.fog)) == 3
    assert set(drawn[:3]) == set(made) and len(drawn) == 4      # a frame each, then the observation
    for _ in range(3):
        env.reset()
    assert len(made) == 3 and len(drawn) == 7
    env.close()


# -- the camera response --------------------------------------------------------------------------

def test_identity_camera_settings_change_nothing():
    levels = np.arange(256)
    np.testing.assert_array_equal(looks.tone_curve(1.0, 1.0, 1.0), levels)
    image = np.random.default_rng(0).integers(0, 256, (128, 128), dtype=np.uint8)
    np.testing.assert_array_equal(looks.CameraResponse(looks.DEFAULT, np.random.default_rng(0))(image), image)
    np.testing.assert_array_equal(looks.motion_blur(image, 0), image)


def test_gain_scales_grey_levels_and_clips():
    half, double = looks.tone_curve(0.5, 1.0, 1.0), looks.tone_curve(2.0, 1.0, 1.0)
    assert (half[200], half[100], half[255], half[0]) == (100, 50, 128, 0)   # 127.5 rounds to even
    assert (double[100], double[127], double[128], double[255]) == (200, 254, 255, 255)
    image = np.random.default_rng(1).integers(0, 256, (128, 128), dtype=np.uint8)
    halved = looks.CameraResponse(dataclasses.replace(looks.DEFAULT, gain=0.5), np.random.default_rng(0))(image)
    np.testing.assert_array_equal(halved, np.rint(image / 2.0))


def test_contrast_pivots_about_mid_grey_and_gamma_darkens_mid_tones():
    low = looks.tone_curve(1.0, 0.5, 1.0)
    assert (low[0], low[255], low[127], low[128]) == (64, 191, 127, 128)      # 63.75, 191.25, 127.25, 127.75
    dark = looks.tone_curve(1.0, 1.0, 2.0)
    assert (dark[0], dark[255]) == (0, 255) and dark[128] == round(255 * (128 / 255) ** 2)


def test_motion_blur_averages_down_the_columns():
    image = np.zeros((6, 3), np.uint8)
    image[3:] = 200          # a bright band below row 3
    blurred = looks.motion_blur(image, 1)
    np.testing.assert_array_equal(blurred[:, 0], [0, 0, 0, 100, 200, 200])
    np.testing.assert_array_equal(looks.motion_blur(image, 3)[:, 0], [0, 0, 0, 50, 100, 150])


def test_sensor_noise_has_the_claimed_sigma_and_no_bias():
    response = looks.CameraResponse(dataclasses.replace(looks.DEFAULT, noise_sigma=8.0), np.random.default_rng(3))
    frames = np.stack([response(np.full((128, 128), 100, np.uint8)) for _ in range(40)]).astype(float)
    assert frames.std() == pytest.approx(8.0, abs=0.3)
    assert frames.mean() == pytest.approx(100.0, abs=0.3)
    assert np.abs(frames[1] - frames[0]).mean() > 4     # a new noise frame every frame


# -- held-out looks render what they claim ---------------------------------------------------------

def test_dusk_and_low_light_are_darker_and_glare_brighter(default_image):
    assert _first_image("dusk").mean() < default_image.mean() - 30
    assert _first_image("noon_glare").mean() > default_image.mean() + 30
    low_light = _first_image("low_light_noisy")
    assert low_light.mean() < default_image.mean() - 30
    assert np.abs(np.diff(low_light, axis=1)).mean() > 2 * np.abs(np.diff(default_image, axis=1)).mean()


def test_overcast_fog_greys_out_the_far_ground(default_image):
    """Heavy fog: the top of the frame (far) moves to the haze grey, the runway's contrast drops."""
    overcast = _first_image("overcast")
    haze_grey = 255 * float(np.dot(mjland.load("land_case1").physics.model.vis.rgba.haze[:3],
                                   [0.299, 0.587, 0.114]))
    assert abs(overcast[:10].mean() - haze_grey) < abs(default_image[:10].mean() - haze_grey) - 20

    def runway_contrast(image):      # the runway ahead (centre columns) against the grass beside it, rows 10-30
        return abs(image[10:30, 58:70].mean() - image[10:30, 10:40].mean())
    assert runway_contrast(overcast) < 0.6 * runway_contrast(default_image)


def test_concrete_changes_only_the_runway_pixels_to_a_lighter_grey(default_image):
    concrete = _first_image("concrete")
    runway_pixels = concrete != default_image
    rows, columns = np.nonzero(runway_pixels)
    assert runway_pixels.sum() > 300
    assert abs(columns.mean() - 63.5) < 3 and rows.mean() < 64    # the runway ahead, centred
    assert concrete[runway_pixels].mean() > default_image[runway_pixels].mean() + 40


def test_worn_paint_loses_paint_but_keeps_the_pavement():
    fresh, worn = runway.texture(), runway.texture(**looks.RUNWAYS["worn_paint"])
    markings = fresh[..., 0] == runway.PAINT
    assert worn[..., 0][markings].mean() < runway.PAINT - 60
    np.testing.assert_array_equal(worn[~markings], fresh[~markings])


def test_mounting_error_turns_the_camera_by_its_angle():
    env = mjland.load("land_case1", look="mount_pitch_deg=2", seed=0)
    env.reset()
    turned = env.physics.named.data.cam_xmat["onboard"].reshape(3, 3)
    plain = mjland.load("land_case1", seed=0)
    plain.reset()
    straight = plain.physics.named.data.cam_xmat["onboard"].reshape(3, 3)
    cosine = np.clip(np.dot(turned[:, 2], straight[:, 2]), -1, 1)
    assert math.degrees(math.acos(cosine)) == pytest.approx(2.0, abs=1e-6)


def test_sky_saturation_zero_makes_the_sky_grey():
    env = mjland.load("land_case1", look="sky_saturation=0", seed=0)
    env.reset()
    model = env.physics.model.ptr
    sky = model.texture("sky").id
    start = model.tex_adr[sky]
    texels = model.tex_data[start:start + model.tex_width[sky] * model.tex_height[sky] * 3].reshape(-1, 3)
    assert np.abs(texels.astype(int) - texels.mean(axis=1, keepdims=True)).max() <= 1


def test_generated_textures_keep_the_file_orientation():
    """A texture compiled from runway.texture() equals the one MuJoCo loads from runway.png."""
    spec = mujoco.MjSpec.from_file(str(asset_path("runway.xml")))
    looks.add_image_texture(spec, "generated", runway.texture())
    model = spec.compile()

    def data(name):
        texture = model.texture(name).id
        start = model.tex_adr[texture]
        return model.tex_data[start:start + model.tex_width[texture] * model.tex_height[texture] * 3]
    np.testing.assert_array_equal(data("generated"), data("runway"))


# -- held-out looks are outside the training draws -------------------------------------------------

def test_no_training_draw_reaches_a_held_out_look():
    for name, look in looks.HELD_OUT.items():
        assert looks.TRAINING.outside(look), f"{name} is a possible training draw"
    assert not set(looks.TRAINING.runway_surface) & {"concrete", "worn_paint"}
    assert "heavy" not in looks.TRAINING.fog
    rng = np.random.default_rng(0)
    for _ in range(500):
        draw = looks.TRAINING.sample(rng)
        assert looks.TRAINING.outside(draw) == []
        assert draw not in looks.HELD_OUT.values()


def test_outside_names_the_fields_out_of_range():
    look = dataclasses.replace(looks.DEFAULT, gain=1.6, runway_surface="concrete")
    assert looks.TRAINING.outside(look) == ["runway_surface", "gain"]


# -- bad input --------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec, message", [
    ("sunset", "Unknown look 'sunset'"),
    ("brightness=0.7", "Unknown look field 'brightness'"),
    ("gain=fast", "gain must be a number"),
    ("gain=-1", r"gain must be a number in \[0.05, 4.0\]"),
    ("fog=soup", "fog must be one of"),
    (3, "look must be None, 'random'"),
])
def test_bad_looks_are_refused_by_name(spec, message):
    with pytest.raises(ValueError, match=message):
        mjland.load("land_case1", look=spec)


def test_bad_ranges_are_refused_by_name():
    with pytest.raises(ValueError, match="look range gain must be a .lo, hi. tuple"):
        dataclasses.replace(looks.TRAINING, gain=(1.2, 0.8))
    with pytest.raises(ValueError, match="look runway_surface must be one of"):
        dataclasses.replace(looks.TRAINING, runway_surface=("asphalt", "gravel"))


def test_looks_need_the_looks_scene():
    env = mjland.load("land_case1")
    with pytest.raises(ValueError, match="scene_physics"):
        looks.SceneLooks(env.physics)


# -- evaluation in a look ---------------------------------------------------------------------------

def test_a_look_changes_only_what_the_camera_sees():
    """The autopilot flies on the state: in a held-out look it flies exactly the same episode."""
    from mjland.evaluate import evaluate_policy as evaluate
    plain = evaluate("land_case1", "autopilot", 1, seed=3)
    dusk = evaluate("land_case1", "autopilot", 1, seed=3, look="dusk")
    assert dusk["episodes"] == plain["episodes"] and dusk["returns"] == plain["returns"]


def test_evaluate_refuses_an_unknown_look():
    from mjland.evaluate import evaluate_policy as evaluate
    with pytest.raises(ValueError, match="Unknown look 'sunrise'"):
        evaluate("land_case1", "autopilot", 1, look="sunrise")


# -- the report tool's bookkeeping (no flying) --------------------------------------------------------

def test_report_cells_tables_and_sweep_points():
    from experiments import looks_report
    summary = dict(episodes=8, success_rate=0.375, terminated_by={"touchdown": 0.75, "time_limit": 0.25},
                   lateral_error=dict(mean=0.4567, worst=1.0))
    assert looks_report.landed_cell(summary) == "3/8; 6 down, lateral 0.46 m"
    crashed = dict(episodes=8, success_rate=0.0, terminated_by={"attitude_border": 1.0}, lateral_error=None)
    assert looks_report.landed_cell(crashed) == "0/8"
    rows = [dict(task="land_random", policy="autopilot", look=look, summary=summary) for look in ("default", "gain=0.5")]
    assert looks_report.markdown(rows, ["default", "gain=0.5", "dusk"]).splitlines()[2:] == [
        "| default | 3/8; 6 down, lateral 0.46 m |", "| gain=0.5 | 3/8; 6 down, lateral 0.46 m |", "| dusk | - |"]
    assert looks_report.sweep_points(["default", "dusk", "gain=1.5", "gain=0.5", "gain=0.7,noise_sigma=8"]) == {
        "gain": [(0.5, "gain=0.5"), (1.0, "default"), (1.5, "gain=1.5")]}
    assert looks_report.parse_policy("land_case2:policies/land_case2.pt", "land_random") == (
        "land_case2", "policies/land_case2.pt")
    assert looks_report.parse_policy("policies/land_random.pt", "land_random") == ("land_random",
                                                                                   "policies/land_random.pt")


def test_report_legend_names_tell_policies_of_the_same_file_name_apart():
    from experiments import looks_report
    assert looks_report.short_names(["docs/runs/a-seed0/policy.pt", "docs/runs/b-seed0/policy.pt",
                                     "policies/land_random.pt", "autopilot"]) == {
        "docs/runs/a-seed0/policy.pt": "a-seed0/policy.pt", "docs/runs/b-seed0/policy.pt": "b-seed0/policy.pt",
        "policies/land_random.pt": "land_random.pt", "autopilot": "autopilot"}
    # The same file flown under two tasks: one name (the legend adds the task).
    assert looks_report.short_names(["x/policy.pt", "x/policy.pt"]) == {"x/policy.pt": "policy.pt"}


def test_report_flown_in_worker_processes_matches_one_process(tmp_path):
    """`--workers 2` spreads the (policy, look) cells over two processes: the same rows in the same order."""
    from experiments import looks_report
    reports = {}
    for workers in (1, 2):
        out = tmp_path / f"workers{workers}"
        looks_report.main(["--policy", "land_case1:policies/land_case1.pt", "--policy", "land_case1:zero",
                           "--episodes", "1", "--looks", "default;gain=0.7", "--workers", str(workers),
                           "--out", str(out)])
        reports[workers] = json.loads((out / "looks.json").read_text())
    cells = {workers: [(row["policy"], row["look"], row["summary"]) for row in report["results"]]
             for workers, report in reports.items()}
    assert [cell[:2] for cell in cells[2]] == [("policies/land_case1.pt", "default"),
                                               ("policies/land_case1.pt", "gain=0.7"),
                                               ("zero", "default"), ("zero", "gain=0.7")]
    assert cells[2] == cells[1]
    assert cells[1][0][2]["success_rate"] == 1.0   # the shipped policy lands its fixed start: real flights


def test_report_worker_takes_one_render_thread_unless_told(monkeypatch):
    """Each worker's llvmpipe would start a render thread per core: N workers on N cores contend."""
    import torch
    from experiments import looks_report
    monkeypatch.setattr(torch, "set_num_threads", lambda count: None)   # this test process keeps its own
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    looks_report._one_thread_each()
    assert os.environ["LP_NUM_THREADS"] == "1"
    monkeypatch.setenv("LP_NUM_THREADS", "0")
    looks_report._one_thread_each()
    assert os.environ["LP_NUM_THREADS"] == "0"


def test_report_refuses_fewer_than_one_worker(tmp_path):
    from experiments import looks_report
    with pytest.raises(ValueError, match="--workers must be at least 1, got 0"):
        looks_report.main(["--policy", "autopilot", "--workers", "0", "--out", str(tmp_path)])
