"""Onboard sensors: what the aircraft itself measures, an IMU and a pitot tube.

Readings, body frame FLU (x forward, y left, z up) as `mjland.tasks.STATE_LAYOUT`, one per
control step, laid out as SENSOR_LAYOUT:

* gyro: body angular rates, rad/s (`LandingPhysics.body_rates`);
* accelerometer: specific force, acceleration minus gravity, m/s^2
  (`LandingPhysics.specific_force`): (0, 0, +g) at rest on level ground, about
  (g sin(pitch), 0, g cos(pitch)) in steady level flight, zero in free fall;
* airspeed: pitot airspeed, m/s, from the differential pressure of the air-relative
  velocity along body x, q = 0.5 rho u |u| (negative when the air comes from behind, as
  PX4's simulated sensor). The pressure carries the noise and bias, and the reading is
  sqrt(2 q / rho), 0 for q <= 0: a pitot cannot tell reverse flow, and below a few m/s
  (q of a few Pa, the size of its errors) it reads mostly its own errors, e.g. about
  1.8 m/s at standstill with a +2 Pa bias, as real ones do on the ground.

Each reading is truth + bias + white noise, clipped to the sensor's full scale (the IMU at
+-2000 deg/s and +-16 g, as PX4's ICM-20602 driver configures it, which touchdown impacts
exceed in this contact model; the pitot at 1 psi). The bias is constant over an episode,
drawn at every reset; the noise is drawn every reading. Both come from the generator passed
in (the task gives it a stream of its own). The IMU's white noise is given as the datasheet
noise density N (units/sqrt(Hz)); a reading is the mean of the IMU's samples over one
control interval dt, whose standard deviation is N / sqrt(dt) (the discretisation of the
Kalibr IMU noise model and the RotorS/PX4 Gazebo IMU plugin). The pitot's noise is a
per-reading standard deviation in Pa. The default numbers and their sources are in
docs/sensors.md. Bias drift within an episode is not modelled: over the 20 s of a landing
it is small against the turn-on bias.

Deliberately absent: position, ground velocity, wind, attitude (an estimator's job from
these readings), barometric height, magnetic heading.
"""

import dataclasses
import math

import numpy as np

from mjland.sim import aero

SENSOR_LAYOUT = (
    ("gyro", 3),                # body angular rates, FLU, rad/s
    ("accelerometer", 3),       # specific force (acceleration minus gravity), FLU, m/s^2
    ("airspeed", 1),            # pitot airspeed, m/s, >= 0
)
SENSOR_SIZE = sum(n for _, n in SENSOR_LAYOUT)

STANDARD_GRAVITY = 9.80665   # m/s^2 per g, to convert datasheet figures
GYRO_RANGE = math.radians(2000.0)            # rad/s, full scale
ACCELEROMETER_RANGE = 16 * STANDARD_GRAVITY  # m/s^2, full scale
PITOT_RANGE = 6894.76                        # Pa: 1 psi, full scale of the MS4525DO-DS5AI001DP
# The size of each reading in a landing (docs/sensors.md, "Ranges in autopilot landings"): 1 rad/s,
# g and 10 m/s. An actor divides its readings by these.
TYPICAL_READING = np.array([1.0] * 3 + [STANDARD_GRAVITY] * 3 + [10.0], np.float32)


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """Noise and bias of the onboard sensors (defaults: docs/sensors.md).

    Args:
      gyro_density: gyro white-noise density, rad/s/sqrt(Hz) (ICM-20602: 4 mdps/sqrt(Hz)).
      gyro_bias: standard deviation of the per-episode gyro bias, each axis, rad/s.
      accelerometer_density: accelerometer white-noise density, m/s^2/sqrt(Hz)
        (ICM-20602: 100 ug/sqrt(Hz)).
      accelerometer_bias: standard deviation of the per-episode accelerometer bias, each axis, m/s^2.
      pitot_noise: standard deviation of the differential pressure of one reading, Pa.
      pitot_bias: standard deviation of the per-episode differential-pressure offset, Pa.
    """
    gyro_density: float = math.radians(0.004)
    gyro_bias: float = math.radians(0.5)
    accelerometer_density: float = 100e-6 * STANDARD_GRAVITY
    accelerometer_bias: float = 20e-3 * STANDARD_GRAVITY
    pitot_noise: float = 2.0
    pitot_bias: float = 2.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < math.inf:
                raise ValueError(f"SensorNoise.{field.name} must be a finite number >= 0, got {value!r}")


NOISELESS = SensorNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def dynamic_pressure(forward_air_speed: float, density: float = aero.RHO) -> float:
    """Pitot differential pressure, Pa, of the air-relative speed along body x (m/s); negative from behind."""
    return 0.5 * density * forward_air_speed * abs(forward_air_speed)


def pitot_airspeed(differential_pressure: float, density: float = aero.RHO) -> float:
    """Airspeed, m/s, that a pitot reads from a differential pressure (Pa); 0 when it is not positive."""
    return math.sqrt(2.0 * max(differential_pressure, 0.0) / density)


class Sensors:
    """The IMU and pitot of one aircraft: noisy, biased readings of `LandingPhysics` quantities.

    Args:
      noise: a `SensorNoise`.
      interval: s between readings (the control timestep), which sets the IMU's noise per reading.
      rng: the `np.random.Generator` of the bias and noise draws.
    """

    def __init__(self, noise: SensorNoise, interval: float, rng: np.random.Generator):
        if not isinstance(noise, SensorNoise):
            raise ValueError(f"noise must be a mjland.sim.sensors.SensorNoise, got {noise!r}")
        if not 0.0 < interval < math.inf:
            raise ValueError(f"interval must be a positive number of seconds, got {interval!r}")
        self.noise = noise
        self.rng = rng
        self._reading_std = np.array([noise.gyro_density / math.sqrt(interval)] * 3
                                     + [noise.accelerometer_density / math.sqrt(interval)] * 3
                                     + [noise.pitot_noise])
        self._bias_std = np.array([noise.gyro_bias] * 3 + [noise.accelerometer_bias] * 3 + [noise.pitot_bias])
        self.bias = np.zeros(SENSOR_SIZE)   # gyro, accelerometer, pitot pressure (Pa), as drawn at reset

    def reset(self) -> None:
        """Draws the episode's biases."""
        self.bias = self._bias_std * self.rng.standard_normal(SENSOR_SIZE)

    def read(self, physics) -> np.ndarray:
        """One reading of `physics` (a `LandingPhysics`), float32, laid out as SENSOR_LAYOUT."""
        return self.measure(physics.body_rates(), physics.specific_force(), physics.air_velocity_body()[0])

    def measure(self, body_rates, specific_force, forward_air_speed: float) -> np.ndarray:
        """One reading of given true body rates (rad/s), specific force (m/s^2) and body-x air speed (m/s).

        Draws the same numbers whatever the noise, so a seed gives the same stream for any `SensorNoise`.
        """
        errors = self.bias + self._reading_std * self.rng.standard_normal(SENSOR_SIZE)
        pressure = min(dynamic_pressure(float(forward_air_speed)) + errors[6], PITOT_RANGE)
        return np.concatenate([np.clip(np.asarray(body_rates) + errors[0:3], -GYRO_RANGE, GYRO_RANGE),
                               np.clip(np.asarray(specific_force) + errors[3:6], -ACCELEROMETER_RANGE,
                                       ACCELEROMETER_RANGE),
                               [pitot_airspeed(pressure)]]).astype(np.float32)


def from_option(option, interval: float):
    """The `Sensors` of a task's `sensors` option (True, False/None or a `SensorNoise`), or None when off.

    Args:
      option: True for the default `SensorNoise`, a `SensorNoise`, or False/None for no sensors.
      interval: s between readings (the control timestep).
    """
    if isinstance(option, SensorNoise):
        noise = option
    elif option is True:
        noise = SensorNoise()
    elif option is False or option is None:
        return None
    else:
        raise ValueError(f"sensors must be True, False or a mjland.sim.sensors.SensorNoise, got {option!r}")
    return Sensors(noise, interval, np.random.default_rng())   # the task reseeds the generator
