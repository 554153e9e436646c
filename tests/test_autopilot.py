"""The scripted autopilot lands every paper case and most random starts (the landability proof).

Its flights skip the image (`image_pipeline=None`, checked to fly the same at the end): the autopilot
flies on the state, and rendering is most of a step."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import mjland
from mjland.evaluate import fly


@pytest.mark.parametrize("task", ["land_case1", "land_case2", "land_case3"])
def test_autopilot_lands_the_paper_cases(task):
    env = mjland.load(task, image_pipeline=None)
    outcome, episode_return = fly(env, mjland.load_policy("autopilot", env))
    assert outcome["terminated_by"] == "touchdown"
    assert outcome["landed"], outcome
    assert outcome["final_height"] < 0.2 and outcome["lateral_error"] < 0.5     # the paper's criteria
    assert 0.0 < outcome["touchdown_x"] < 50.0
    assert episode_return > 0.0


def test_autopilot_lands_90_percent_of_random_starts_near_the_centreline():
    env = mjland.load("land_random", seed=0, image_pipeline=None)
    policy = mjland.load_policy("autopilot", env)
    outcomes = [fly(env, policy)[0] for _ in range(50)]
    assert np.mean([o["landed"] for o in outcomes]) >= 0.9
    # A teacher with margin under the 0.5 m limit: its students scatter around its touchdowns.
    # (The gains before K_BANK 4 and FINAL_PER_OFFSET 15 averaged 0.16 m on these starts; now 0.10.)
    assert np.mean([o["lateral_error"] for o in outcomes if o["lateral_error"] is not None]) < 0.13


def test_autopilot_needs_its_feedback():
    """Flying the autopilot's first command open-loop does not land: the feedback is doing the work."""
    env = mjland.load("land_case2", image_pipeline=None)
    policy = mjland.load_policy("autopilot", env)
    first = policy(env.reset())
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step(first)
    assert not env.task.outcome["landed"]


def test_command_line_prints_the_outcome():
    result = subprocess.run([sys.executable, "-m", "mjland.autopilot", "--task", "land_case1"],
                            capture_output=True, text=True, timeout=120, check=True)
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    assert outcome["landed"] is True and outcome["terminated_by"] == "touchdown"


def test_unknown_policy_lists_the_valid_ones(case1_env):
    with pytest.raises(ValueError, match="autopilot"):
        mjland.load_policy("pilot", case1_env)


@pytest.mark.parametrize("bounded", [True, False])
def test_autopilot_intercept_stays_inside_the_yaw_border(bounded, monkeypatch):
    """An aligned random start 7.4 m right of the centreline, heading 15 deg away from it: plain L1 (and a
    nose not held inside the border) turns in past the 35 deg yaw border and ends the episode; the bounded
    course lands."""
    from mjland.autopilot import Autopilot
    from mjland.tasks import RANDOM_BORDERS, Start, _environment
    if not bounded:
        monkeypatch.setattr(Autopilot, "_course_limits", lambda self, airspeed: (-math.pi, math.pi))
        monkeypatch.setattr(Autopilot, "_heading_limits", lambda self: (-math.pi, math.pi))
    env = _environment(Start((-12.1, -7.4, 12.9), math.radians(-14.8), 11.0), RANDOM_BORDERS, image_pipeline=None)
    outcome, _ = fly(env, mjland.load_policy("autopilot", env))
    if bounded:
        assert outcome["landed"], outcome
    else:
        assert outcome["terminated_by"] == "attitude_border"


def _light_turbulence_flights(episodes, **autopilot):
    """The outcomes of the autopilot (`Autopilot(env, **autopilot)`) on the first `episodes` land_random
    starts and gust streams of light turbulence of seed 2 (seed 0's are too easy to tell the laws apart)."""
    from mjland.autopilot import Autopilot
    from mjland.sim import turbulence
    env = mjland.load("land_random", seed=2, state=True, image_pipeline=None, weather=mjland.Weather(turbulence="light"))
    assert env.task.turbulence_w20 == pytest.approx(turbulence.LEVELS["light"])
    pilot = Autopilot(env, **autopilot)
    return [fly(env, pilot)[0] for _ in range(episodes)]


@pytest.fixture(scope="module")
def told_light_turbulence():
    """The autopilot told the turbulence (its default) on 60 light-turbulence starts: the first 30 are
    the gust-adjusted approach's, all 60 the ground L1's and the air-data wind's (their tests share a
    worker: it flies once)."""
    return _light_turbulence_flights(60)


@pytest.mark.xdist_group("told_light_turbulence")
def test_gust_adjusted_approach_lands_more_in_light_turbulence(told_light_turbulence):
    """Told the turbulence (W20), the autopilot flies final faster, keeps power in the flare and tracks
    the centreline tighter in the float; on the same seeded starts and gust streams that lands more than
    its still-air law, which ignores the report."""
    adjusted = sum(o["landed"] for o in told_light_turbulence[:30])   # assumed_w20=None: the report's W20
    still_air_law = sum(o["landed"] for o in _light_turbulence_flights(30, assumed_w20=0.0))
    assert adjusted >= still_air_law + 4, (adjusted, still_air_law)


def test_assumed_gust_margin_flies_faster_in_calm_air_and_still_lands():
    """A teacher for training across calm and gusty episodes flies one law in both: with light
    turbulence's margin assumed, calm-air touchdowns come faster (sigma_u = 1.5 m/s on final) and land."""
    from mjland.autopilot import Autopilot

    def touchdowns(assumed_w20):
        env = mjland.load("land_random", seed=4, state=True, image_pipeline=None)
        pilot = Autopilot(env, assumed_w20=assumed_w20)
        return [fly(env, pilot)[0] for _ in range(8)]

    margin, plain = touchdowns("light"), touchdowns(None)
    assert all(o["landed"] for o in margin), [o["missed_limits"] or o["terminated_by"] for o in margin]
    faster = np.mean([o["airspeed"] for o in margin]) - np.mean([o["airspeed"] for o in plain])
    assert faster > 0.5, faster
    with pytest.raises(ValueError, match="light"):
        Autopilot(mjland.load("land_case1"), assumed_w20="gale")


def test_autopilot_reads_each_episodes_turbulence_at_its_start():
    from mjland.autopilot import Autopilot
    env = mjland.load("land_random", seed=5, state=True, image_pipeline=None,
                      weather=mjland.Weather(turbulence="moderate", fraction=0.5))
    pilot, fixed = Autopilot(env), Autopilot(env, assumed_w20=0.0)
    seen = set()
    for _ in range(10):
        timestep = env.reset()
        pilot(timestep), fixed(timestep)
        if env.task.turbulence_w20:
            assert pilot.gust_speed == pytest.approx(3.03, abs=0.01)   # moderate's sigma_u near the ground
        else:
            assert pilot.gust_speed == 0.0
        assert fixed.gust_speed == 0.0
        seen.add(bool(env.task.turbulence_w20))
    assert seen == {True, False}


@pytest.mark.xdist_group("told_light_turbulence")
def test_tighter_ground_l1_keeps_the_float_on_the_centreline_in_side_gusts(told_light_turbulence, monkeypatch):
    """Below GROUND_L1_HEIGHT in turbulence the L1 distance shortens: on the same seeded light-turbulence
    starts and gust streams, fewer touchdowns end more than 0.5 m off the centreline than with one L1."""
    from mjland.autopilot import Autopilot

    def lateral_misses_and_landings(outcomes):
        return sum("lateral" in (o["missed_limits"] or []) for o in outcomes), sum(o["landed"] for o in outcomes)

    # Measured: 2 lateral misses and 52 landed; with one L1 10 and 43.
    tight = lateral_misses_and_landings(told_light_turbulence)
    monkeypatch.setattr(Autopilot, "GROUND_L1", Autopilot.L1)
    one_l1 = lateral_misses_and_landings(_light_turbulence_flights(60))
    assert tight[0] + 4 <= one_l1[0] and tight[1] > one_l1[1], (tight, one_l1)


@pytest.mark.xdist_group("told_light_turbulence")
def test_air_data_wind_crabs_into_side_gusts_and_lands_more(told_light_turbulence, monkeypatch):
    """In turbulence the crab and slip fly against the wind the air data measure (low-passed over
    AIR_DATA_WIND_TAU), not only the told mean: on the same starts and gust streams fewer touchdowns end
    off the centreline, and more land, than with the estimate frozen at the told mean (calm here)."""
    from mjland.autopilot import Autopilot

    def lateral_misses_and_landings(outcomes):
        return sum("lateral" in (o["missed_limits"] or []) for o in outcomes), sum(o["landed"] for o in outcomes)

    # Measured: 2 lateral misses and 52 landed; frozen at the mean 8 and 45.
    measured = lateral_misses_and_landings(told_light_turbulence)
    monkeypatch.setattr(Autopilot, "AIR_DATA_WIND_TAU", math.inf)   # dt / tau = 0: the estimate never moves
    told_mean = lateral_misses_and_landings(_light_turbulence_flights(60))
    assert measured[0] + 4 <= told_mean[0] and measured[1] > told_mean[1], (measured, told_mean)


def test_air_data_wind_estimate_low_passes_ground_less_air_velocity():
    """The wind the law flies against in turbulence starts at the told mean and moves towards ground
    velocity less the air-relative velocity (pitot and vanes, body frame turned into the world) by
    dt / AIR_DATA_WIND_TAU each step; without turbulence it stays the told wind."""
    from mjland.autopilot import Autopilot
    from mjland.tasks import STATE_SLICES, STATE_SIZE
    # A quarter turn of yaw puts body x along world +y and body y (left) along world -x; nose 90 deg up,
    # body x along world +z; right wing 90 deg down, body y (left) along world +z.
    quarter = math.pi / 2
    assert Autopilot._world_from_body((1.0, 2.0, 3.0), Autopilot._body_axes(0.0, 0.0, quarter)) == pytest.approx(
        (-2.0, 1.0, 3.0))
    assert Autopilot._world_from_body((1.0, 0.0, 0.0), Autopilot._body_axes(0.0, quarter, 0.0)) == pytest.approx(
        (0.0, 0.0, 1.0))
    assert Autopilot._world_from_body((0.0, 1.0, 0.0), Autopilot._body_axes(quarter, 0.0, 0.0)) == pytest.approx(
        (0.0, 0.0, 1.0))
    roll, pitch, yaw = 0.2, -0.1, 0.7
    axes = Autopilot._body_axes(roll, pitch, yaw)
    body_y = Autopilot._world_from_body((0.0, 1.0, 0.0), axes)
    velocity = np.array([9.0, 1.5, -0.8])
    assert Autopilot._body_lateral(velocity, axes) == pytest.approx(velocity @ body_y)

    air_world = np.array([10.0, -1.0, -0.5])   # air-relative velocity; the wind is velocity - air_world
    rotation = np.column_stack([Autopilot._world_from_body(axis, axes) for axis in np.eye(3)])
    state = np.zeros(STATE_SIZE)
    state[STATE_SLICES["position"]] = (-30.0, 0.0, 8.0)
    state[STATE_SLICES["velocity"]] = velocity
    state[STATE_SLICES["attitude"]] = (roll, pitch, yaw)
    state[STATE_SLICES["air_velocity"]] = rotation.T @ air_world
    for turbulence, told in (("light", (1.0, 0.0, 0.0)), (None, (1.0, 0.0, 0.0))):
        env = mjland.load("land_random", seed=0, image_pipeline=None, weather=mjland.Weather(turbulence=turbulence))
        env.reset()
        pilot = Autopilot(env, wind=told)
        pilot.reset()
        pilot.act(state)
        fraction = env.control_timestep() / Autopilot.AIR_DATA_WIND_TAU
        measured = np.array([velocity[0] - air_world[0], velocity[1] - air_world[1], 0.0])   # vertical: told
        if turbulence:
            assert pilot._wind == pytest.approx(np.array(told) + fraction * (measured - np.array(told)))
            for _ in range(round(20 / fraction)):   # 20 time constants
                pilot.act(state)
            assert pilot._wind == pytest.approx(measured, abs=1e-6)
        else:
            assert pilot._wind == pytest.approx(told)


# -- steady wind: crab, decrab in the flare, slip ----------------------------------------------------

def _level_state(x, height, ground_speed, heading, air_velocity_body=(10.0, 0.0, 0.0)):
    """A flight state (STATE_LAYOUT) flying wings level along +x at `ground_speed`, nose at `heading`."""
    from mjland.autopilot import Autopilot
    from mjland.tasks import STATE_SIZE
    state = np.zeros(STATE_SIZE)
    state[0:3] = (x, 0.0, height + Autopilot.BELLY_HEIGHT)
    state[3] = ground_speed
    state[8] = heading
    state[17] = 0.3
    state[18:21] = air_velocity_body
    return state


@pytest.mark.parametrize("crosswind", [2.0, -3.0])
def test_crab_angle_is_asin_of_the_crosswind_over_the_airspeed(crosswind):
    """Told a crosswind v, flying the centreline at ground speed Vg, the nose is held at the crab angle
    -asin(v / V_air), V_air = sqrt(Vg^2 + v^2) (into the wind: right for air blowing to +y): there the
    rudder is neutral; with the nose on the runway heading it yaws into the wind by K_SIDESLIP x crab."""
    from mjland.autopilot import Autopilot
    env = mjland.load("land_random", seed=0, image_pipeline=None)
    env.reset()
    pilot = Autopilot(env, wind=(0.0, crosswind, 0.0))
    ground_speed = 10.0
    crab = -math.asin(crosswind / math.hypot(ground_speed, crosswind))
    assert pilot.crab_heading(math.atan2(-crosswind, ground_speed)) == pytest.approx(crab)
    crabbed = pilot.act(_level_state(-20.0, 8.0, ground_speed, crab))
    assert crabbed[3] == pytest.approx(0.0, abs=1e-9)
    uncrabbed = pilot.act(_level_state(-20.0, 8.0, ground_speed, 0.0))
    assert uncrabbed[3] == pytest.approx(-Autopilot.K_SIDESLIP * crab, rel=1e-6)   # > 0: nose right


def test_decrab_starts_with_the_flare_and_stays():
    """Above FLARE_IDLE_HEIGHT on a shallow glide the nose keeps the 3 m/s crab (17 deg); once the flare has
    begun it is held within DECRAB_HEADING (5 deg) of the runway, for the rest of the episode."""
    from mjland.autopilot import Autopilot
    env = mjland.load("land_random", seed=0, image_pipeline=None)
    env.reset()
    pilot = Autopilot(env, wind=(0.0, 3.0, 0.0))
    air_track = math.atan2(-3.0, 10.0)
    pilot.act(_level_state(-25.0, Autopilot.FLARE_IDLE_HEIGHT + 0.05, 10.0, air_track))
    assert pilot.crab_heading(air_track) == pytest.approx(air_track)
    pilot.act(_level_state(-24.6, Autopilot.FLARE_IDLE_HEIGHT - 0.05, 10.0, air_track))
    assert pilot.crab_heading(air_track) == pytest.approx(-Autopilot.DECRAB_HEADING)
    pilot.act(_level_state(-24.2, 3.0, 10.0, air_track))   # a bounce does not bring the crab back
    assert pilot.crab_heading(air_track) == pytest.approx(-Autopilot.DECRAB_HEADING)
    pilot.reset()
    assert pilot.crab_heading(air_track) == pytest.approx(air_track)


def test_slip_side_force_and_bank_limit_against_hand_calculations():
    """The slip's acceleration across the air-relative velocity is (-CY_beta qbar S + T) sin(beta) / m, and
    near the ground the bank that holds it stays under PX4's wingtip-strike roll 2 (h + clearance) / span."""
    from mjland.autopilot import Autopilot
    from mjland.sim import aero
    pilot = Autopilot(mjland.load("land_case1"))
    beta, airspeed, thrust = math.radians(12), 9.0, 4.0
    qbar_s = 0.5 * 1.18 * 9.0 ** 2 * 0.47
    expected = (0.30733083402856576 * qbar_s + 4.0) * math.sin(beta) / 2.65
    assert pilot.slip_acceleration(beta, airspeed, thrust) == pytest.approx(expected)
    assert pilot.slip_acceleration(-beta, airspeed, thrust) == pytest.approx(-expected)
    # On the belly (h = 0) the wingtip touches at 2 x 0.165 / 2.59 rad = 7.3 deg.
    assert pilot._ground_bank_limit(0.0, math.radians(6)) == pytest.approx(2 * 0.165 / aero.WING_SPAN)
    assert pilot._ground_bank_limit(0.0, 0.0) == pytest.approx(Autopilot.GROUND_BANK_LIMIT)   # calm: as before
    assert pilot._ground_bank_limit(0.0, math.radians(2)) == pytest.approx(Autopilot.GROUND_BANK_LIMIT
                                                                           + math.radians(2))


@pytest.mark.parametrize("crosswind", [3.0, -3.0])
def test_autopilot_lands_case1_in_a_3_m_s_crosswind_from_either_side(crosswind):
    """The crab alone (17 deg) would cross case 1's 15 deg yaw border: the nose stops inside it and the rest
    is slipped; the flare decrabs to 5 deg and the touchdown lands within every limit."""
    env = mjland.load("land_case1", state=True, image_pipeline=None, weather=mjland.Weather(wind=(0.0, crosswind, 0.0)))
    outcome, _ = fly(env, mjland.load_policy("autopilot", env))
    assert outcome["landed"], outcome
    assert outcome["heading_error_deg"] < 10.0 and outcome["lateral_error"] < 0.5


def test_autopilot_lands_a_random_start_in_crosswind_that_the_wind_blind_law_misses():
    """A land_random start in a 2 m/s crosswind from the right: told the wind, the autopilot lands; told
    calm air (the law before the wind law), its nose follows the ground track and it touches down a metre
    off the centreline."""
    from mjland.autopilot import Autopilot

    def outcome(told_wind):
        env = mjland.load("land_random", seed=3, state=True, image_pipeline=None,
                          weather=mjland.Weather(wind=(0.0, 2.0, 0.0)))
        return fly(env, Autopilot(env, wind=told_wind))[0]

    told, blind = outcome(None), outcome((0.0, 0.0, 0.0))
    assert told["landed"], told
    assert not blind["landed"] and "lateral" in blind["missed_limits"], blind


@pytest.mark.parametrize("floor", [True, False])
def test_a_crosswise_start_with_the_wind_behind_it_comes_back_from_its_overshoot(floor, monkeypatch):
    """A crosswise land_random start 25.5 m off the centreline with a 3 m/s crosswind behind its leg cannot
    turn inside that room: it overshoots by 14 m. With WIND_COURSE_FLOOR L1 comes back at 18 deg of track
    and it lands; held to the border's track into the wind (11 deg) it touches down 2.7 m off the line."""
    from mjland.autopilot import Autopilot
    from mjland.tasks import RANDOM_BORDERS, Start, _environment
    if not floor:
        monkeypatch.setattr(Autopilot, "WIND_COURSE_FLOOR", Autopilot.COURSE_FLOOR)
        monkeypatch.setattr(Autopilot, "WIND_ARC_MIN_HEADING", Autopilot.ARC_MIN_HEADING)
    env = _environment(Start((-6.45, 25.52, 12.03), math.radians(-93.26), 10.97), RANDOM_BORDERS,
                       image_pipeline=None, weather=mjland.Weather(wind=(0.0, -3.0, 0.0)))
    outcome, _ = fly(env, mjland.load_policy("autopilot", env))
    if floor:
        assert outcome["landed"], outcome
    else:
        assert not outcome["landed"] and outcome["lateral_error"] > 1.0, outcome


def test_told_wind_is_refused_unless_three_finite_numbers():
    from mjland.autopilot import Autopilot
    env = mjland.load("land_case1")
    for bad in [(0.0, 2.0), (0.0, float("nan"), 0.0), "east"]:
        with pytest.raises(ValueError, match="wind must be 3 finite numbers"):
            Autopilot(env, wind=bad)


def test_autopilot_lands_the_same_without_rendering_the_image():
    """`image_pipeline=None` drops the image (most of a step's time) and nothing the autopilot flies on."""
    outcomes = []
    for pipeline in ("direct", None):
        env = mjland.load("land_case1", state=True, image_pipeline=pipeline,
                          weather=mjland.Weather(wind=(0.0, 2.0, 0.0)))
        assert ("image" in env.observation_spec()) == (pipeline is not None)
        outcomes.append(fly(env, mjland.load_policy("autopilot", env))[0])
    assert outcomes[0] == outcomes[1] and outcomes[0]["landed"], outcomes
