"""Headless rendering smoke tests: what the onboard camera must see."""

import numpy as np
import pytest

import mjland
from mjland.sim import rendering


def _runway_centre_column(image, rows):
    """Mean column of the dark asphalt (well below the grass luminance) over `rows`."""
    band = image[rows, :, 0].astype(float)
    grass = np.median(band)
    columns = [np.flatnonzero(row < grass - 20) for row in band]
    centres = [c.mean() for c in columns if len(c) >= 3]
    assert centres, "no runway visible in the image band"
    return float(np.mean(centres))


def test_reset_renders_a_non_blank_grey_image(case1_env):
    image = case1_env.reset().observation["image"]
    assert image.shape == (128, 128, 1) and image.dtype == np.uint8
    assert image.std() > 5
    assert image.min() < 90 < image.max()          # asphalt dark, grass lighter


def test_case1_centreline_in_the_middle_column(case1_env):
    image = case1_env.reset().observation["image"]
    assert abs(_runway_centre_column(image, slice(0, 40)) - 63.5) < 4


def test_case2_runway_appears_left_of_centre():
    """The aircraft starts 2 m right of the centreline: the runway lies to its left in the image."""
    image = mjland.load("land_case2").reset().observation["image"]
    assert _runway_centre_column(image, slice(0, 40)) < 60


def test_paper_pipeline_sees_the_same_runway():
    env = mjland.load("land_case1", image_pipeline="paper")
    image = env.reset().observation["image"]
    assert image.shape == (128, 128, 1) and image.dtype == np.uint8
    assert abs(_runway_centre_column(image, slice(0, 40)) - 63.5) < 4


def test_observation_does_not_show_the_aircraft(case1_env):
    """The airframe (geom group 2) is hidden from its own camera: hiding it changes nothing visible."""
    case1_env.reset()
    physics = case1_env.physics
    renderer = rendering.make_renderer(physics.model.ptr, 128, 128)
    renderer.update_scene(physics.data.ptr, camera="onboard")
    with_aircraft = rendering.to_grey(renderer.render())
    renderer.close()
    observed = case1_env.task.get_observation(physics)["image"][:, :, 0]
    assert np.mean(np.abs(with_aircraft.astype(int) - observed)) < 1.0


def test_surfaces_visibly_move_when_commanded(case1_env):
    """A chase view of the tail changes where the elevator and rudder are when they deflect."""
    case1_env.reset()
    physics = case1_env.physics
    renderer = rendering.make_renderer(physics.model.ptr, 120, 160)
    camera = rendering.chase_camera(physics, distance=2.5, azimuth=150, elevation=-20)

    def render_with(deflection):
        for name in ("elevator", "rudder", "left_aileron", "right_aileron", "flaps", "right_flap"):
            physics.named.data.qpos[name] = deflection
        physics.forward()
        renderer.update_scene(physics.data.ptr, camera)
        return renderer.render().astype(int)

    up, down = render_with(-0.35), render_with(0.35)
    renderer.close()
    changed = np.abs(up - down).sum(axis=2) > 60
    assert changed.sum() > 100


def test_missing_gl_names_the_packages(monkeypatch):
    def no_gl(*args, **kwargs):
        raise AttributeError("'NoneType' object has no attribute 'glGetError'")
    monkeypatch.setattr(rendering.mujoco, "Renderer", no_gl)
    env = mjland.load("land_case1")
    with pytest.raises(RuntimeError, match="libegl1.*libosmesa6"):
        env.reset()
