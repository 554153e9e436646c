"""dm_control landing tasks: the paper's three cases and randomised starts.

World frame: z up, runway centreline from the origin along +x. The agent sees
only the onboard camera image (`image`, (128, 128, 1) uint8); `state=True` adds
the privileged flight state for baselines and critics (layout: STATE_LAYOUT);
`sensors=True` adds what the aircraft itself measures, IMU and pitot (`sensors`,
layout: `mjland.sim.sensors.SENSOR_LAYOUT`).

Reward, the paper's equation (1):
  normal:   r = -W1 dx^2 - W2 |y| - W3 |z| - W4 |yaw| + B
  position border crossed:  r = -M      attitude border crossed:  r = -N
where dx = x - x_glide(z) is the along-runway distance from the aircraft to the
reference glide path (GLIDE_SLOPE_DEG through the aim point AIM_X), i.e. how far
ahead (dx > 0, below the path) or behind (dx < 0, above it) the aircraft is; y is
the lateral offset from the centreline, z the height and yaw the heading
relative to the runway (+x).
"""

import collections
import dataclasses
import math

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.utils import containers
from dm_env import specs

from mjland.sim import aero, looks, runway, sensors as onboard, turbulence
from mjland.sim.physics import ACTUATORS, LandingPhysics, euler_to_quat
from mjland.sim.rendering import IMAGE_SIZE, PIPELINES, OnboardCamera
from mjland.weather import CALM, Weather

SUITE = containers.TaggedTasks()

CONTROL_TIMESTEP = 0.04     # s: 25 Hz control, 10 physics substeps of 4 ms
TIME_LIMIT = 20.0           # s
INITIAL_DEFLECTIONS = dict(left_aileron=-0.35, right_aileron=-0.35, elevator=-0.35, rudder=0.0, flaps=-0.35)

STATE_LAYOUT = (
    ("position", 3),            # world x, y, z of the centre of mass, m
    ("velocity", 3),            # world ground velocity, m/s
    ("attitude", 3),            # roll (right wing down +), pitch (nose up +), yaw (left of +x +), rad
    ("body_rates", 3),          # angular velocity in body FLU, rad/s
    ("surfaces", 5),            # actual left_aileron, right_aileron, elevator, rudder, flaps, rad
    ("throttle", 1),            # lagged throttle state, 0..1
    ("air_velocity", 3),        # air-relative velocity in body FLU (pitot and vanes), m/s
)
STATE_SIZE = sum(n for _, n in STATE_LAYOUT)
STATE_SLICES = {name: slice(sum(n for _, n in STATE_LAYOUT[:i]), sum(n for _, n in STATE_LAYOUT[:i + 1]))
                for i, (name, _) in enumerate(STATE_LAYOUT)}   # e.g. state[STATE_SLICES["attitude"]]


def unpack_state(state) -> dict:
    """The privileged `state` vector as {STATE_LAYOUT field: its values}."""
    return {name: state[part] for name, part in STATE_SLICES.items()}


@dataclasses.dataclass(frozen=True)
class Start:
    """An initial condition: position (m), heading (rad, left of +x positive), airspeed (m/s)."""
    position: tuple
    heading: float
    speed: float


@dataclasses.dataclass(frozen=True)
class Borders:
    """Flight-area limits; crossing one ends the episode with a penalty.

    Position: x, y, z ranges (m). Attitude: |pitch| <= pitch, |roll| <= roll,
    yaw within yaw_margin of the interval between the start heading and the
    runway heading (rad).
    """
    x: tuple
    y: tuple
    z: tuple = (0.0, 15.0)
    pitch: float = math.radians(60)
    roll: float = math.radians(15)
    yaw_margin: float = math.radians(15)


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Uniform offsets drawn around a start at every reset (the robustness tests of the README).

    position: +- world x, y, z offsets, m; heading_deg: +- heading offset, deg; speed: +- airspeed, m/s.
    """
    position: tuple = (3.0, 2.0, 1.0)
    heading_deg: float = 5.0
    speed: float = 1.0

    def apply(self, start: Start, rng: np.random.Generator) -> Start:
        offset = rng.uniform(-1.0, 1.0, size=3) * np.asarray(self.position)
        return Start(tuple(float(v) for v in np.asarray(start.position) + offset),
                     start.heading + math.radians(rng.uniform(-self.heading_deg, self.heading_deg)),
                     start.speed + rng.uniform(-self.speed, self.speed))


PERTURBATION = Perturbation()   # "a few metres of position, a few degrees of heading, +-1 m/s"

# The paper's cases (section 5.3) and borders (section 5.2).
CASE1 = Start((-25.0, 0.0, 12.0), 0.0, 10.0)
CASE2 = Start((-25.0, -2.0, 12.0), 0.0, 10.0)
CASE3 = Start((-4.5, 28.0, 12.0), -math.pi / 2, 10.0)
ALIGNED_BORDERS = Borders(x=(-30.0, 50.0), y=(-10.0, 10.0))
# Deviation: the paper's +-15 deg roll and yaw make case 3 impossible (it starts
# 90 deg off the runway and needs ~20-26 deg of bank for a 28 m turn radius).
CROSSWISE_BORDERS = Borders(x=(-10.0, 50.0), y=(-30.0, 30.0), roll=math.radians(35))
RANDOM_BORDERS = Borders(x=(-40.0, 100.0), y=(-35.0, 35.0), roll=math.radians(35), yaw_margin=math.radians(35))

# land_random draws: 3 of 4 starts roughly aligned, 1 of 4 crosswise like case 3.
RANDOM_ALIGNED = dict(x=(-30.0, -10.0), y=(-8.0, 8.0), z=(9.0, 14.0), heading_deg=(-20.0, 20.0))
RANDOM_CROSSWISE = dict(x=(-8.0, 0.0), y=(24.0, 30.0), z=(10.0, 13.0), heading_off_deg=(-15.0, 15.0))
RANDOM_SPEED = (9.5, 13.0)
RANDOM_CROSSWISE_SHARE = 0.25


def sample_random_start(rng: np.random.Generator) -> Start:
    """A land_random start: aligned (75 %) or crosswise from either side (25 %)."""
    speed = rng.uniform(*RANDOM_SPEED)
    if rng.uniform() < RANDOM_CROSSWISE_SHARE:
        side = 1.0 if rng.uniform() < 0.5 else -1.0     # +y side flies towards -y
        r = RANDOM_CROSSWISE
        heading = -side * math.pi / 2 + math.radians(rng.uniform(*r["heading_off_deg"]))
        return Start((rng.uniform(*r["x"]), side * rng.uniform(*r["y"]), rng.uniform(*r["z"])), heading, speed)
    r = RANDOM_ALIGNED
    return Start((rng.uniform(*r["x"]), rng.uniform(*r["y"]), rng.uniform(*r["z"])),
                 math.radians(rng.uniform(*r["heading_deg"])), speed)


class Landing(control.Task):
    """Land on the runway centreline from a start, seeing only the onboard camera."""

    # Reward, equation (1) (see the module docstring).
    W1, W2, W3, W4, B = 0.0005, 0.05, 0.03, 0.3, 1.0
    M, N = 50.0, 50.0
    AIM_X = 20.0                 # m: aiming-point marking of the runway
    GLIDE_SLOPE_DEG = 15.0       # reference glide path through (AIM_X, 0)
    # `landed`: stricter than the paper's final height < 0.2 m, lateral error < 0.5 m.
    LANDED_LATERAL = 0.5         # m
    LANDED_HEADING_DEG = 10.0
    LANDED_ROLL_DEG = 10.0
    LANDED_SINK_RATE = 1.5       # m/s

    def __init__(self, start, borders, weather=CALM, state=False, image_pipeline="direct", seed=None,
                 time_limit=TIME_LIMIT, control_timestep=CONTROL_TIMESTEP, perturbation=None, sensors=False,
                 look=None):
        """Args:
          start: a `Start`, or a callable rng -> `Start` drawn at every reset.
          borders: the `Borders` of the flight area.
          weather: the `mjland.Weather` flown: steady wind and Dryden turbulence; default calm.
          state: also observe the privileged `state` vector.
          sensors: also observe the onboard `sensors` (IMU and pitot): True for the default
            `onboard.SensorNoise`, or a `SensorNoise`; their noise has its own stream.
          image_pipeline: 'direct' (render 128x128), 'paper' (640x480 -> 128x128), or None: no
            `image` (for state-feedback policies such as the autopilot; rendering is most of a step).
          seed: seeds the start draws, the turbulence, the sensor noise, the looks and the weather draws
            (separate streams).
          time_limit: episode length in s (must match the environment's).
          control_timestep: s per agent step (the turbulence update interval).
          perturbation: a `Perturbation` applied to every start (from the start stream), or None.
          look: what the camera sees (`mjland.sim.looks`): None, the scene as it is; 'random', a
            `looks.TRAINING` draw every episode; a held-out or parameterised look name ('dusk',
            'gain=0.7'); a `looks.Look` or a `looks.LookRanges`. Needs `looks.scene_physics()`.
        """
        if not isinstance(weather, Weather):
            raise ValueError(f"weather must be a mjland.Weather, got {weather!r}")
        if perturbation is not None and not isinstance(perturbation, Perturbation):
            raise ValueError(f"perturbation must be a mjland.tasks.Perturbation or None, got {perturbation!r}")
        if image_pipeline is not None and image_pipeline not in PIPELINES:
            raise ValueError(f"Unknown image pipeline {image_pipeline!r}; valid: {sorted(PIPELINES)} or None")
        self._start = start
        self._perturbation = perturbation
        self.borders = borders
        self.weather = weather
        self._wind = np.asarray(weather.wind)
        self._state = state
        self._image_pipeline = image_pipeline
        self._time_limit = time_limit
        self._control_timestep = control_timestep
        self._turbulence = (None if weather.w20 is None else
                            turbulence.DrydenTurbulence(weather.w20, np.random.default_rng(), weather.axes))
        self._gusty = self._turbulence is not None   # this episode flies in the turbulence
        self._sensors = onboard.from_option(sensors, control_timestep)
        source = looks.resolve(look)
        self._looks = None if source is None else looks.Looks(source, image_pipeline)
        self.reseed(seed)
        self._camera = None
        self.outcome = None
        self.yaw_range = None    # (lo, hi) rad of the episode's yaw border, set at each reset

    @property
    def turbulence_w20(self) -> float:
        """W20 (m/s) of the episode's Dryden turbulence, 0 without it: what a gust report tells a pilot."""
        return self._turbulence.w20 if self._gusty else 0.0

    @property
    def steady_wind(self) -> np.ndarray:
        """The episode's steady wind (world, m/s): what a wind report tells a pilot (never the gusts)."""
        return self._wind.copy()

    @property
    def look(self):
        """The episode's `looks.Look`, None without looks."""
        return self._looks.look if self._looks else None

    # -- episode -----------------------------------------------------------------
    def initialize_episode(self, physics):
        start = self._start(self._start_rng) if callable(self._start) else self._start
        if self._perturbation is not None:
            start = self._perturbation.apply(start, self._start_rng)
        self.start = start
        trim = aero.level_trim(start.speed)
        data = physics.named.data
        data.qpos["techpod"][:3] = start.position
        data.qpos["techpod"][3:] = euler_to_quat(0.0, trim["pitch"], start.heading)
        data.qvel["techpod"][:3] = (start.speed * math.cos(start.heading), start.speed * math.sin(start.heading), 0.0)
        data.qvel["techpod"][3:] = 0.0
        for name, angle in INITIAL_DEFLECTIONS.items():
            data.qpos[name] = angle
            physics.named.data.ctrl[name] = angle
        data.qpos["right_flap"] = INITIAL_DEFLECTIONS["flaps"]
        physics.data.act[:] = trim["throttle"]
        physics.named.data.ctrl["throttle"] = trim["throttle"]
        physics.touchdown = None
        if self.weather.drawn:
            wind, w20 = self.weather.draw(self._weather_rng)
            self._wind = np.asarray(wind)
            if self._turbulence:
                self._turbulence.w20 = w20
        physics.wind = tuple(self._wind)
        if self._turbulence:
            self._turbulence.reset()
            # A fraction of 1 draws nothing: the gusts are those of a run without the option.
            self._gusty = (self.weather.fraction == 1.0
                           or self._turbulence.rng.random() < self.weather.fraction)
        lo, hi = sorted((start.heading, 0.0))
        self.yaw_range = (lo - self.borders.yaw_margin, hi + self.borders.yaw_margin)
        if self._sensors:
            self._sensors.reset()
        if self._looks:
            self._looks.start_episode(physics, self._looks_rng)
        self._ended_by = None
        self.outcome = None

    def action_spec(self, physics):
        return dm_mujoco.action_spec(physics)

    def before_step(self, action, physics):
        action = np.asarray(action, dtype=float)
        if action.shape != (len(ACTUATORS),):
            raise ValueError(f"action must have shape ({len(ACTUATORS)},) = {ACTUATORS}, got shape {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = [ACTUATORS[i] for i in np.flatnonzero(~np.isfinite(action))]
            raise ValueError(f"action has non-finite values (NaN/inf) for {bad}")
        physics.wind = tuple(self._wind + self._gust(physics))
        physics.set_control(action)   # MuJoCo clamps to each actuator's ctrlrange

    def _gust(self, physics):
        if not self._gusty:
            return np.zeros(3)
        u, v, w = self._turbulence.step(physics.airspeed(), physics.height(), self._control_timestep)
        yaw = physics.orientation()[2]
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * u - s * v, s * u + c * v, w])

    def after_step(self, physics):
        self._ended_by = self._end_condition(physics)
        if self._ended_by is not None:
            self.outcome = self._make_outcome(physics)

    def _end_condition(self, physics):
        x, y, z = physics.position()
        b = self.borders
        if physics.touchdown is not None:
            return "touchdown"
        if not (b.x[0] <= x <= b.x[1] and b.y[0] <= y <= b.y[1] and b.z[0] <= z <= b.z[1]):
            return "position_border"
        roll, pitch, yaw = physics.orientation()
        if abs(pitch) > b.pitch or abs(roll) > b.roll or not self.yaw_range[0] <= yaw <= self.yaw_range[1]:
            return "attitude_border"
        if physics.time() >= self._time_limit - 0.5 * physics.timestep():
            return "time_limit"
        return None

    def _make_outcome(self, physics):
        touchdown = physics.touchdown
        outcome = dict(landed=False, terminated_by=self._ended_by, touchdown_x=None,
                       final_height=physics.height(), lateral_error=None, heading_error_deg=None,
                       sink_rate=None, airspeed=None, roll_deg=None, pitch_deg=None, missed_limits=None,
                       steps=int(round(physics.time() / self._control_timestep)),
                       duration_s=float(physics.time()))
        if touchdown is not None:
            x, y, _ = touchdown["position"]
            heading_error = math.degrees(abs(math.atan2(math.sin(touchdown["yaw"]), math.cos(touchdown["yaw"]))))
            outcome.update(touchdown_x=float(x), lateral_error=float(abs(y)), heading_error_deg=heading_error,
                           sink_rate=float(-touchdown["velocity"][2]), airspeed=float(touchdown["airspeed"]),
                           roll_deg=math.degrees(touchdown["roll"]), pitch_deg=math.degrees(touchdown["pitch"]))
            exceeded = dict(off_runway=not (0.0 <= x <= runway.LENGTH and abs(y) <= runway.WIDTH / 2),
                            lateral=outcome["lateral_error"] > self.LANDED_LATERAL,
                            heading=heading_error > self.LANDED_HEADING_DEG,
                            roll=abs(outcome["roll_deg"]) > self.LANDED_ROLL_DEG,
                            sink=outcome["sink_rate"] > self.LANDED_SINK_RATE)
            outcome["missed_limits"] = [limit for limit, missed in exceeded.items() if missed]
            outcome["landed"] = not outcome["missed_limits"]
        return outcome

    def reseed(self, seed) -> None:
        """Restarts the start draws, the turbulence, the sensor noise, the looks and the weather draws
        from `seed`, as separate streams."""
        # Children are keyed by index: each stream is the same whichever of the others are on.
        start, gusts, sensor_noise, looks_seed, weather_seed = np.random.SeedSequence(seed).spawn(5)
        self._start_rng = np.random.default_rng(start)
        self._looks_rng = np.random.default_rng(looks_seed)
        self._weather_rng = np.random.default_rng(weather_seed)
        if self._turbulence:
            self._turbulence.rng = np.random.default_rng(gusts)
        if self._sensors:
            self._sensors.rng = np.random.default_rng(sensor_noise)

    def rng_state(self) -> dict:
        """The random streams' states (start draws, turbulence, sensor noise, looks, weather), for exact
        resumes."""
        return dict(start=self._start_rng.bit_generator.state,
                    turbulence=self._turbulence.rng.bit_generator.state if self._turbulence else None,
                    sensors=self._sensors.rng.bit_generator.state if self._sensors else None,
                    looks=self._looks_rng.bit_generator.state, weather=self._weather_rng.bit_generator.state)

    def set_rng_state(self, state: dict) -> None:
        self._start_rng.bit_generator.state = state["start"]
        if self._turbulence:
            self._turbulence.rng.bit_generator.state = state["turbulence"]
        if self._sensors:
            self._sensors.rng.bit_generator.state = state["sensors"]
        self._looks_rng.bit_generator.state = state["looks"]
        self._weather_rng.bit_generator.state = state["weather"]

    # -- observation, reward, termination ----------------------------------------
    def observation_spec(self, physics):
        spec = collections.OrderedDict()
        if self._image_pipeline:
            spec["image"] = specs.BoundedArray((IMAGE_SIZE, IMAGE_SIZE, 1), np.uint8, 0, 255, name="image")
        if self._state:
            spec["state"] = specs.Array((STATE_SIZE,), np.float64, name="state")
        if self._sensors:
            spec["sensors"] = specs.Array((onboard.SENSOR_SIZE,), np.float32, name="sensors")
        return spec

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        if self._image_pipeline:
            if self._camera is None:
                self._camera = self._looks or OnboardCamera(physics, self._image_pipeline)
            obs["image"] = self._camera.render()
        if self._state:
            obs["state"] = flight_state_vector(physics)
        if self._sensors:
            obs["sensors"] = self._sensors.read(physics)
        return obs

    def glide_path_error(self, x, z):
        """dx of equation (1): x minus the x where the reference glide path has height z, m."""
        return x - (self.AIM_X - z / math.tan(math.radians(self.GLIDE_SLOPE_DEG)))

    def get_reward(self, physics):
        if self._ended_by == "position_border":
            return -self.M
        if self._ended_by == "attitude_border":
            return -self.N
        x, y, z = physics.position()
        yaw = physics.orientation()[2]
        dx = self.glide_path_error(x, z)
        return -self.W1 * dx * dx - self.W2 * abs(y) - self.W3 * abs(z) - self.W4 * abs(yaw) + self.B

    def get_termination(self, physics):
        if self._ended_by in ("touchdown", "position_border", "attitude_border"):
            return 0.0
        return None   # the time limit is a truncation: the environment ends it with discount 1


def flight_state_vector(physics) -> np.ndarray:
    """The privileged `state` observation, laid out as STATE_LAYOUT."""
    return np.concatenate([physics.position(), physics.velocity(), physics.orientation(), physics.body_rates(),
                           physics.surface_deflections(), [physics.throttle()], physics.air_velocity_body()])


def _environment(start, borders, control_timestep=CONTROL_TIMESTEP, time_limit=TIME_LIMIT, **options):
    """The control.Environment of a `Landing` task; `options` as `Landing`'s."""
    physics = LandingPhysics.from_scene() if options.get("look") is None else looks.scene_physics()
    check_timing(control_timestep, time_limit, physics.timestep())
    task = Landing(start, borders, time_limit=time_limit, control_timestep=control_timestep, **options)
    return control.Environment(physics, task, time_limit=time_limit, control_timestep=control_timestep)


def check_timing(control_timestep, time_limit, step: float) -> None:
    """Refuses a control step that is not a positive multiple of the physics `step` (s), or a time
    limit shorter than one control step."""
    if isinstance(control_timestep, bool) or not isinstance(control_timestep, (int, float)) \
            or not math.isfinite(control_timestep) or control_timestep <= 0 \
            or abs(control_timestep / step - round(control_timestep / step)) > 1e-6:
        raise ValueError(f"control_timestep must be a positive multiple of the {step * 1000:g} ms physics step, "
                         f"got {control_timestep!r}")
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not math.isfinite(time_limit) \
            or time_limit < control_timestep:
        raise ValueError(f"time_limit must be a finite number of seconds >= control_timestep "
                         f"({control_timestep} s), got {time_limit!r}")


@SUITE.add("paper")
def land_case1(**options):
    """Case 1: aligned with the centreline, (-25, 0, 12) m, 10 m/s along +x.

    Args:
      **options: control_timestep, time_limit, weather, state, sensors, image_pipeline, seed,
        perturbation, look (see `Landing`).
    """
    return _environment(CASE1, ALIGNED_BORDERS, **options)


@SUITE.add("paper")
def land_case2(**options):
    """Case 2: parallel to the centreline, 2 m to its right, (-25, -2, 12) m, 10 m/s along +x."""
    return _environment(CASE2, ALIGNED_BORDERS, **options)


@SUITE.add("paper")
def land_case3(**options):
    """Case 3: crosswise, (-4.5, 28, 12) m, 10 m/s along -y; needs a 90 deg left turn."""
    return _environment(CASE3, CROSSWISE_BORDERS, **options)


@SUITE.add("random")
def land_random(**options):
    """Random starts across and beyond the three cases (see `sample_random_start`)."""
    return _environment(sample_random_start, RANDOM_BORDERS, **options)
