"""Task behaviour: borders, equation (1), outcome, determinism and bad input."""

import math

import numpy as np
import pytest

import mjland
from mjland.sim.physics import euler_to_quat
from mjland.tasks import STATE_SIZE, unpack_state

NEUTRAL = np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.25])


def _place(env, position=None, rpy=None, velocity=None):
    """Overwrites the aircraft state after a reset (no new episode)."""
    physics = env.physics
    if position is not None:
        physics.data.qpos[0:3] = position
    if rpy is not None:
        physics.data.qpos[3:7] = euler_to_quat(*rpy)
    if velocity is not None:
        physics.data.qvel[0:3] = velocity
    physics.forward()


@pytest.fixture(scope="module")
def case1():
    """One land_case1 env (images, no state) for the tests that reset it and place the aircraft: a new
    one's first frame costs about 0.4 CPU-s (its GL context)."""
    return mjland.load("land_case1")


def test_specs_and_first_observation():
    env = mjland.load("land_case1", state=True)
    spec = env.action_spec()
    assert spec.shape == (6,)
    np.testing.assert_allclose(spec.minimum, [-0.35] * 5 + [0.0])
    np.testing.assert_allclose(spec.maximum, [0.35] * 5 + [1.0])
    obs_spec = env.observation_spec()
    assert list(obs_spec) == ["image", "state"]
    assert obs_spec["image"].shape == (128, 128, 1) and obs_spec["image"].dtype == np.uint8
    timestep = env.reset()
    assert timestep.observation["image"].shape == (128, 128, 1)
    assert timestep.observation["state"].shape == (STATE_SIZE,) == (21,)
    state = unpack_state(timestep.observation["state"])
    np.testing.assert_allclose(state["position"], [-25, 0, 12])
    np.testing.assert_allclose(state["velocity"], [10, 0, 0])             # along +x
    roll, pitch, yaw = state["attitude"]
    assert roll == pytest.approx(0) and yaw == pytest.approx(0)
    assert pitch == pytest.approx(math.radians(6.47), abs=2e-3)           # level trim pitch at 10 m/s
    np.testing.assert_allclose(state["body_rates"], 0.0, atol=1e-12)
    np.testing.assert_allclose(state["surfaces"], [-0.35, -0.35, -0.35, 0.0, -0.35])   # paper's initial deflections
    assert 0.0 < state["throttle"][0] < 1.0                              # the trim throttle
    np.testing.assert_allclose(state["air_velocity"], [10 * np.cos(pitch), 0.0, -10 * np.sin(pitch)], atol=1e-9)
    image_only = mjland.load("land_case1")
    assert list(image_only.observation_spec()) == ["image"]


@pytest.mark.parametrize("name, position, velocity", [
    ("land_case3", (-4.5, 28.0, 12.0), (0.0, -10.0, 0.0)),
    ("land_case2", (-25.0, -2.0, 12.0), (10.0, 0.0, 0.0)),
])
def test_paper_starts(name, position, velocity):
    state = mjland.load(name, state=True).reset().observation["state"]
    np.testing.assert_allclose(state[0:3], position)
    np.testing.assert_allclose(state[3:6], velocity, atol=1e-9)


@pytest.mark.parametrize("position, expected", [
    ((50.5, 0.0, 5.0), "position_border"),
    ((0.0, -10.5, 5.0), "position_border"),
    ((-30.5, 0.0, 5.0), "position_border"),
    ((0.0, 0.0, 15.2), "position_border"),
])
def test_position_borders(position, expected, case1):
    env = case1
    env.reset()
    _place(env, position=position, rpy=(0, 0.1, 0), velocity=(10, 0, 0.5))
    timestep = env.step(NEUTRAL)
    assert timestep.last() and timestep.discount == 0.0
    assert timestep.reward == -env.task.M
    assert env.task.outcome["terminated_by"] == expected
    assert env.task.outcome["landed"] is False and env.task.outcome["touchdown_x"] is None
    assert env.task.outcome["missed_limits"] is None


@pytest.mark.parametrize("rpy", [(math.radians(20), 0.1, 0.0), (0.0, math.radians(65), 0.0),
                                 (0.0, 0.1, math.radians(20)), (0.0, 0.1, math.radians(-20))])
def test_attitude_borders(rpy, case1):
    env = case1
    env.reset()
    _place(env, rpy=rpy)
    timestep = env.step(NEUTRAL)
    assert timestep.last() and timestep.discount == 0.0
    assert timestep.reward == -env.task.N
    assert env.task.outcome["terminated_by"] == "attitude_border"


def test_case3_yaw_border_spans_the_turn():
    """Case 3 starts at yaw -90 deg: not a border crossing; -110 deg (turning away) is."""
    env = mjland.load("land_case3")
    env.reset()
    assert env.step(NEUTRAL).mid()
    _place(env, rpy=(0.0, 0.1, math.radians(-110)))
    assert env.step(NEUTRAL).last()
    assert env.task.outcome["terminated_by"] == "attitude_border"


def test_touchdown_ends_the_episode_with_touchdown_values(case1):
    env = case1
    env.reset()
    _place(env, position=(10.0, 0.3, 0.13), rpy=(0.0, 0.05, math.radians(4)), velocity=(9.0, 0.0, -0.8))
    timestep = env.step(NEUTRAL)
    outcome = env.task.outcome
    assert timestep.last() and timestep.discount == 0.0
    assert outcome["terminated_by"] == "touchdown"
    assert 10.0 < outcome["touchdown_x"] < 10.4
    assert outcome["lateral_error"] == pytest.approx(0.3, abs=0.02)
    assert outcome["heading_error_deg"] == pytest.approx(4, abs=0.5)
    assert outcome["sink_rate"] > 0.5
    assert outcome["final_height"] < 0.2
    assert outcome["landed"] is True     # on the runway, 0.3 m off, 4 deg, sink < 1.5 m/s
    assert outcome["missed_limits"] == []
    assert set(outcome) == {"landed", "terminated_by", "touchdown_x", "final_height", "lateral_error",
                            "heading_error_deg", "sink_rate", "airspeed", "roll_deg", "pitch_deg",
                            "missed_limits", "steps", "duration_s"}


def test_a_missed_landing_names_each_limit_it_exceeded(case1):
    env = case1
    env.reset()
    _place(env, position=(10.0, 0.8, 0.13), rpy=(0.0, 0.05, math.radians(14)), velocity=(9.0, 0.0, -2.5))
    env.step(NEUTRAL)
    outcome = env.task.outcome
    assert outcome["terminated_by"] == "touchdown" and outcome["landed"] is False
    assert outcome["lateral_error"] > 0.5 and outcome["heading_error_deg"] > 10 and outcome["sink_rate"] > 1.5
    assert outcome["missed_limits"] == ["lateral", "heading", "sink"]


def test_touchdown_off_the_runway_is_not_a_landing(case1):
    env = case1
    env.reset()
    _place(env, position=(-5.0, 0.0, 0.13), velocity=(9.0, 0.0, -0.8))   # short of the threshold
    env.step(NEUTRAL)
    assert env.task.outcome["terminated_by"] == "touchdown"
    assert env.task.outcome["landed"] is False and env.task.outcome["missed_limits"] == ["off_runway"]


def test_time_limit_is_a_truncation():
    env = mjland.load("land_case1", time_limit=0.4)
    env.reset()
    steps = [env.step(NEUTRAL) for _ in range(10)]
    assert all(t.mid() for t in steps[:-1])
    assert steps[-1].last() and steps[-1].discount == 1.0
    assert env.task.outcome["terminated_by"] == "time_limit"
    assert env.task.outcome["steps"] == 10 and env.task.outcome["duration_s"] == pytest.approx(0.4)


def test_reward_is_equation_1():
    """r = -w1 dx^2 - w2 |y| - w3 |z| - w4 |yaw| + b, dx = x - (20 - z / tan 15 deg)."""
    env = mjland.load("land_case2", state=True)
    env.reset()
    _place(env, position=(-12.0, 3.0, 8.0), rpy=(0.0, 0.05, math.radians(-8)))
    timestep = env.step(NEUTRAL)
    x, y, z = timestep.observation["state"][0:3]
    yaw = timestep.observation["state"][8]
    dx = x - (20.0 - z / math.tan(math.radians(15.0)))
    expected = -0.0005 * dx ** 2 - 0.05 * abs(y) - 0.03 * abs(z) - 0.3 * abs(yaw) + 1.0
    assert timestep.reward == pytest.approx(expected, rel=1e-9)
    assert timestep.reward != pytest.approx(1.0, abs=0.1)   # every term contributes here


def test_same_seed_same_episode_and_starts_vary():
    def rollout(seed):
        env = mjland.load("land_random", seed=seed, state=True, weather=mjland.Weather(turbulence="moderate"))
        starts, images = [], []
        for _ in range(2):
            timestep = env.reset()
            starts.append(timestep.observation["state"][:6].copy())
            for _ in range(5):
                timestep = env.step(NEUTRAL)
            images.append(timestep.observation["image"].copy())
        return np.array(starts), images, timestep.observation["state"]

    a, b, c = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[2], b[2])
    assert all(np.array_equal(i, j) for i, j in zip(a[1], b[1]))
    assert not np.array_equal(a[0][0], a[0][1])      # a new start each episode
    assert not np.array_equal(a[0], c[0])            # another seed, other starts


def test_random_starts_cover_the_documented_ranges():
    env = mjland.load("land_random", seed=0, state=True)
    aligned, crosswise = [], []
    for _ in range(80):
        env.task.initialize_episode(env.physics)
        start = env.task.start
        (crosswise if abs(start.heading) > math.radians(45) else aligned).append(start)
    assert 0.12 < len(crosswise) / 80 < 0.4
    xs = [s.position[0] for s in aligned]
    ys = [s.position[1] for s in aligned]
    assert -30 <= min(xs) and max(xs) <= -10 and min(ys) < -5 and max(ys) > 5
    assert all(9 <= s.position[2] <= 14 and 9.5 <= s.speed <= 13 for s in aligned + crosswise)
    assert all(abs(s.heading) <= math.radians(20) for s in aligned)
    assert {math.copysign(1, s.position[1]) for s in crosswise} == {1.0, -1.0}


def test_perturbed_starts_stay_within_the_documented_offsets():
    from mjland.tasks import CASE3, PERTURBATION
    env = mjland.load("land_case3", seed=0, state=True, perturbation=PERTURBATION)
    starts = []
    for _ in range(60):
        timestep = env.reset()
        starts.append(env.task.start)
        state = timestep.observation["state"]
        np.testing.assert_allclose(state[:3], env.task.start.position, atol=1e-9)   # flown from there
    offsets = np.array([np.subtract(s.position, CASE3.position) for s in starts])
    headings = np.degrees([s.heading - CASE3.heading for s in starts])
    speeds = np.array([s.speed - CASE3.speed for s in starts])
    for axis, limit in enumerate(PERTURBATION.position):
        assert np.all(np.abs(offsets[:, axis]) <= limit) and np.ptp(offsets[:, axis]) > limit   # spread, bounded
    assert np.all(np.abs(headings) <= PERTURBATION.heading_deg) and np.ptp(headings) > PERTURBATION.heading_deg
    assert np.all(np.abs(speeds) <= PERTURBATION.speed) and np.ptp(speeds) > PERTURBATION.speed
    again = mjland.load("land_case3", seed=0, perturbation=PERTURBATION)
    again.reset()
    assert again.task.start == starts[0]                          # seeded
    with pytest.raises(ValueError, match="Perturbation"):
        mjland.load("land_case1", perturbation=3.0)


@pytest.mark.parametrize("action, message", [
    (np.array([0, 0, np.nan, 0, 0, 0.2]), "NaN"),
    (np.array([0, 0, 0, 0, 0, np.inf]), "throttle"),
    (np.zeros(5), "shape"),
    (np.zeros((2, 6)), "shape"),
])
def test_bad_action_raises_and_env_stays_usable(action, message, case1):
    env = case1
    env.reset()
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert env.reset().first()
    assert env.step(NEUTRAL).mid()


def test_bad_options_name_the_problem():
    with pytest.raises(ValueError, match="land_case1, land_case2, land_case3, land_random"):
        mjland.load("land_case4")
    with pytest.raises(ValueError, match="light"):
        mjland.Weather(turbulence="hurricane")
    with pytest.raises(ValueError, match="direct"):
        mjland.load("land_case1", image_pipeline="fisheye")
    for wind in ((1.0, 2.0), (0.0, float("nan"), 0.0), "north"):
        with pytest.raises(ValueError, match="wind must be 3 finite numbers"):
            mjland.Weather(wind=wind)
    with pytest.raises(ValueError, match="wind must be three numbers x,y,z"):
        mjland.Weather.from_text(wind="1,2")
    for timestep in (0.041, 0.0, -0.04, float("nan")):
        with pytest.raises(ValueError, match="positive multiple of the 4 ms physics step"):
            mjland.load("land_case1", control_timestep=timestep)
    for limit in (-1.0, 0.0, float("inf")):
        with pytest.raises(ValueError, match="time_limit must be a finite number of seconds"):
            mjland.load("land_case1", time_limit=limit)
    for fraction in (1.5, -0.1, "half", True):
        with pytest.raises(ValueError, match="turbulence fraction must be a number in"):
            mjland.Weather(turbulence="light", fraction=fraction)
    with pytest.raises(ValueError, match="needs a turbulence level"):
        mjland.Weather(fraction=0.5)
    with pytest.raises(ValueError, match="turbulence axes 'w' need a turbulence level"):
        mjland.Weather(axes="w")
    with pytest.raises(ValueError, match="subset of 'uvw'"):
        mjland.Weather(turbulence="light", axes="z")
    with pytest.raises(ValueError, match="weather must be a mjland.Weather"):
        mjland.load("land_case1", weather=(0, 2, 0))
    with pytest.raises(ValueError, match=r"Unknown option\(s\) \['wind'\].*weather=mjland.Weather"):
        mjland.load("land_case1", wind=(0.0, 2.0, 0.0))


def test_steady_wind_is_air_relative():
    """A 3 m/s headwind (air moving towards -x) adds 3 m/s of airspeed at the same ground speed."""
    env = mjland.load("land_case1", weather=mjland.Weather(wind=(-3.0, 0.0, 0.0)))
    env.reset()
    env.step(NEUTRAL)
    ground_speed = np.linalg.norm(env.physics.velocity())
    assert env.physics.airspeed() == pytest.approx(ground_speed + 3.0, abs=0.3)


def test_turbulence_moves_the_air():
    env = mjland.load("land_case1", weather=mjland.Weather(turbulence="moderate"), seed=1)
    env.reset()
    winds = []
    for _ in range(60):
        env.step(NEUTRAL)
        winds.append(env.physics.wind)
    winds = np.array(winds)
    assert winds.std(axis=0).max() > 0.3
    calm = mjland.load("land_case1")
    calm.reset()
    calm.step(NEUTRAL)
    assert calm.physics.wind == (0.0, 0.0, 0.0)


def test_turbulence_axes_fly_those_components_of_the_same_gusts_in_the_world_frame():
    """Vertical gusts alone keep world-z, the horizontal ones x and y, of the same noise draws: equal to
    the full turbulence's at the first step, close after it (airspeed and height shape the filters)."""
    winds = {}
    for axes in ("uvw", "w", "uv"):
        env = mjland.load("land_case2", weather=mjland.Weather(turbulence="moderate", axes=axes), seed=3)
        env.reset()
        winds[axes] = []
        for _ in range(25):
            env.step(NEUTRAL)
            winds[axes].append(env.physics.wind)
    full, vertical, horizontal = (np.array(winds[axes]) for axes in ("uvw", "w", "uv"))
    assert np.all(full != 0.0)
    np.testing.assert_array_equal(vertical[0], full[0] * [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(horizontal[0], full[0] * [1.0, 1.0, 0.0])
    assert np.all(vertical[:, :2] == 0.0) and np.all(horizontal[:, 2] == 0.0)
    for kept, i in ((vertical, 2), (horizontal, 0), (horizontal, 1)):
        assert np.corrcoef(kept[:, i], full[:, i])[0, 1] > 0.99   # measured 0.9996 and more


def test_turbulence_fraction_flies_that_share_of_episodes_in_gusts_and_the_rest_calm():
    env = mjland.load("land_case1", weather=mjland.Weather(turbulence="light", fraction=0.3), seed=2)
    gusty = 0
    for _ in range(60):
        env.reset()
        winds = []
        for _ in range(5):
            env.step(NEUTRAL)
            winds.append(env.physics.wind)
        if env.task.turbulence_w20:
            gusty += 1
            assert np.abs(winds).max() > 0.0
        else:
            assert np.all(np.array(winds) == 0.0)
    assert 9 <= gusty <= 27, gusty   # binomial(60, 0.3): mean 18, sd 3.5
    # A fraction of 1 draws nothing from the gust stream: the same gusts as without the option.
    whole, default = (mjland.load("land_case1", weather=mjland.Weather(turbulence="light", **extra), seed=2)
                      for extra in (dict(fraction=1.0), {}))
    for env in (whole, default):
        env.reset()
        env.step(NEUTRAL)
    assert whole.physics.wind == default.physics.wind != (0.0, 0.0, 0.0)
