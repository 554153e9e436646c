"""A scripted landing autopilot: the classical baseline flying the same six commands.

State feedback on the privileged flight state (mjland.tasks.STATE_LAYOUT):

* lateral: L1 guidance onto the runway centreline (Park, Deyst and How, 2004):
  a lateral acceleration 2 V^2 / L1 sin(eta) towards a point L1 ahead on the
  centreline, turned into a bank command (limited below the task's roll border),
  tracked by the ailerons; the rudder cancels sideslip. The point's bearing stays
  inside the episode's yaw border, which a steep intercept would cross.
* steady wind (its mean told, as from a wind report: the task's `weather.wind` or the
  `wind` argument; never the gusts): the sideslip is that of the velocity through the
  told air, so the nose crabs into the wind (asin(v_cross / V_air)) while L1 steers the
  ground track; the crab stops 5 deg inside the yaw border, and once the flare begins
  the nose turns to within 5 deg of the runway heading (the decrab). What the nose does
  not crab is flown as a slip: the rudder holds it against the weathercock moment, the
  bank holds off its side force (wing low into the wind, up to the roll that would put
  a wingtip on the ground), and a yaw damper steadies the nose. The L1 course limits
  are the ground tracks of the border's headings in that wind. See docs/wind.md.
* longitudinal: full flaps, a glide towards an aim point on the runway (the
  flight-path angle that reaches it from here, along the expected path), then an
  exponential flare that asymptotes to a small sink rate; pitch tracks the
  flight-path command with the elevator, the throttle holds the approach speed
  on the glide and idles in the flare.
* gusts: in turbulence (its intensity known, as from a gust report) the approach
  speed on final rises by the low-altitude RMS of the horizontal gusts (half the
  gust factor, peak gusts taken as 2 sigma), and the throttle keeps holding that
  speed through the flare instead of idling (until it floats past the last aim
  point), so a gust that cuts the airspeed in the float does not drop the
  aircraft; below 2 m the L1 distance shortens to 11 m, so that the float, where the
  bank is held small, tracks the centreline against side gusts. The wind that the crab,
  decrab and slip work against is the one its own air data measure (ground velocity less
  the air-relative velocity of pitot and vanes, low-passed over 0.25 s, horizontal),
  starting from the told mean: a side gust near the ground is crabbed and slipped like a
  steady crosswind instead of drifting the float off the centreline. The flare is slower
  and aims at a lower final sink, with a stiffer flight-path loop, because a downdraught
  adds its speed to the touchdown sink within a tenth of a second. Without turbulence
  nothing changes. `assumed_w20` instead flies one gust margin in every episode, calm
  or not (a teacher whose law the camera need not tell apart).

    python -m mjland.autopilot --task land_case1      # one episode, prints the outcome as JSON
    python -m mjland.autopilot --task land_random --episodes 50 --seed 0   # plus a summary line
    python -m mjland.autopilot --task land_random --episodes 50 --assumed_turbulence light   # margin in calm air
    python -m mjland.autopilot --task land_case1 --wind 0,3,0    # 3 m/s crosswind from the right
"""

import json
import math

import numpy as np
from absl import flags

from mjland import cli

from mjland.sim import aero, turbulence
from mjland.sim.physics import SURFACE_LIMIT
from mjland.tasks import flight_state_vector, unpack_state
from mjland.weather import Weather

GRAVITY = 9.81


def _clip(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


class Autopilot:
    """policy(timestep) -> action for a landing environment (uses privileged state)."""

    APPROACH_SPEED = 10.0        # m/s, with full flaps (stall ~8.3 m/s)
    FLAPS = 0.35                 # rad, landing flaps
    AIM_X = 18.0                 # m, where the glide path meets the ground
    FINAL_LENGTH = 60.0          # m of straight final planned after a 90 deg turn
    FINAL_PER_OFFSET = 15.0      # m of extra final per metre of lateral offset
    AIM_BORDER_MARGIN = 15.0     # m, the aim point stays this far before the far x border
    GLIDE_LIMITS_DEG = (-14.0, -2.0)
    FLARE_TAU = 0.8              # s, time constant of the exponential flare
    FLARE_FINAL_SINK = 0.35      # m/s, sink rate the flare asymptotes to
    FLARE_IDLE_HEIGHT = 1.0      # m, in still air the throttle idles below this height
    # In turbulence: a slower flare to a lower sink, a stiffer flight-path loop (docs/wind.md).
    GUST_FLARE_TAU, GUST_FLARE_FINAL_SINK, GUST_K_GAMMA = 1.0, 0.2, 1.0
    AIR_DATA_WIND_TAU = 0.25     # s, low-pass of the wind the air data measure, in turbulence
    BELLY_HEIGHT = 0.115         # m, centre-of-mass height when resting on the belly
    L1 = 16.0                    # m, L1 guidance distance near the centreline
    GROUND_L1, GROUND_L1_HEIGHT = 11.0, 2.0   # m: in turbulence, a tighter L1 below this height
    COURSE_MARGIN = math.radians(10)     # the L1 course stays this far inside the task's yaw border
    COURSE_FLOOR = math.radians(3)       # ... but may always converge this steeply
    WIND_COURSE_MARGIN = math.radians(7)   # in a told wind, where the crab limit and yaw damper guard the nose
    # In a told mean wind the border's tracks into it are shallow (11 deg at 3 m/s): after an overshoot
    # downwind of the centreline, L1 may come back this steeply (the crab limit holds the nose, a slip
    # makes up the rest), and the tangent arc takes over only beyond WIND_ARC_MIN_HEADING.
    WIND_COURSE_FLOOR = math.radians(18)
    ARC_MIN_HEADING = math.radians(12)   # converging faster than this: fly a tangent arc
    WIND_ARC_MIN_HEADING = math.radians(21)
    ROLL_IN_TIME = 1.2           # s, lateral distance allowed for rolling into the arc
    BANK_LIMIT = math.radians(30)
    BANK_MARGIN = math.radians(3)   # below the task's roll border
    GROUND_BANK_LIMIT, BANK_PER_METRE = math.radians(4), math.radians(8)   # near the ground
    K_BANK, ROLL_RATE_LIMIT, K_ROLL_RATE = 4.0, 0.8, 0.3
    K_GAMMA, K_PITCH, K_PITCH_RATE, K_PITCH_INTEGRAL = 0.5, 1.4, 0.12, 0.6
    K_SPEED = 0.12
    K_SIDESLIP, K_YAW_RATE = 1.0, 0.8   # rad per rad; rad per rad/s, in a told wind only
    FINAL_HEADING = math.radians(15)   # on final (gust speed added): track this close to the runway's
    FINAL_OFFSET = 5.0                 # ... and this close (m) to the centreline
    # Steady wind (told, as from a wind report): crab on final, decrab in the flare, slip the rest.
    DECRAB_HEADING = math.radians(5)         # the flare turns the nose to within this of the runway
    HEADING_BORDER_MARGIN = math.radians(5)  # the crab stays this far inside the episode's yaw border
    WING_CLEARANCE = 0.165                   # m, wingtip bottom above the ground, wings level on the belly

    def __init__(self, env, assumed_w20=None, wind=None):
        """Args:
          env: a landing environment (its task's borders, yaw range, W20 and steady wind are read).
          assumed_w20: W20 (m/s) whose gust margin the approach flies in every episode; None:
            each episode's own (`Landing.turbulence_w20`, as from a gust report).
          wind: the steady wind (world x, y, z, m/s, the velocity of the air) the approach is
            flown for; None: the task's own (`Landing.weather.wind`, as from a wind report).
            The gusts are never read.
        """
        if assumed_w20 is not None:
            assumed_w20 = turbulence.wind_at_20_ft(assumed_w20)
        if wind is not None:
            wind = np.asarray(Weather(wind=wind).wind)   # refuses anything but 3 finite numbers
        self._env = env
        self._assumed_w20 = assumed_w20
        self._told_wind = wind
        borders = getattr(env.task, "borders", None)
        self._bank_limit = min(self.BANK_LIMIT, borders.roll - self.BANK_MARGIN) if borders else self.BANK_LIMIT
        # Touch down well before the far x border (the flare floats ~10 m past the aim point).
        self._aim_x_limit = borders.x[1] - self.AIM_BORDER_MARGIN if borders else math.inf
        self._trim = aero.level_trim(self.APPROACH_SPEED, flaps=self.FLAPS)
        self._dt = env.control_timestep()
        self.reset()

    def reset(self):
        self._pitch_integral = 0.0
        w20 = self._assumed_w20
        if w20 is None:
            w20 = getattr(self._env.task, "turbulence_w20", 0.0)   # drawn per episode: read at each start
        # sigma_u near the ground (0 without turbulence: the intensities scale with W20).
        self._gust_speed = turbulence.dryden_parameters(0.0, w20)[0]
        wind = self._told_wind
        if wind is None:   # the episode's steady wind (drawn per episode or not), never the gusts
            wind = getattr(self._env.task, "steady_wind", np.zeros(3))
        self._mean_wind = np.asarray(wind, dtype=float)
        self._wind = self._mean_wind.copy()   # what the crab and slip fly against
        told_mean_wind = bool(self._mean_wind.any())
        self._arc_min_heading = self.WIND_ARC_MIN_HEADING if told_mean_wind else self.ARC_MIN_HEADING
        self._course_floor = self.WIND_COURSE_FLOOR if told_mean_wind else self.COURSE_FLOOR
        self._decrabbed = False   # set in the flare, for the rest of the episode

    @property
    def gust_speed(self) -> float:
        """m/s the approach speed on final rises by in this episode (sigma_u near the ground)."""
        return self._gust_speed

    def __call__(self, timestep):
        if timestep.first():
            self.reset()
        state = timestep.observation.get("state") if hasattr(timestep.observation, "get") else None
        if state is None:
            state = flight_state_vector(self._env.physics)
        return self.act(np.asarray(state, dtype=float))

    # -- the control law -----------------------------------------------------------
    def act(self, state):
        fields = unpack_state(state)
        x, y, z = fields["position"]
        vx, vy, vz = fields["velocity"]
        roll, pitch, yaw = fields["attitude"]
        wx, wy, wz = fields["body_rates"]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        airspeed = float(np.linalg.norm(fields["air_velocity"]))   # pitot: what the throttle holds
        ground_speed = max(math.hypot(vx, vy), 1.0)
        track = math.atan2(vy, vx)
        height = z - self.BELLY_HEIGHT
        axes = self._body_axes(roll, pitch, yaw)
        if self._gust_speed:
            self._measure_wind(fields, axes)
        flare_tau, flare_final_sink, k_gamma = (
            (self.GUST_FLARE_TAU, self.GUST_FLARE_FINAL_SINK, self.GUST_K_GAMMA) if self._gust_speed
            else (self.FLARE_TAU, self.FLARE_FINAL_SINK, self.K_GAMMA))

        # Longitudinal: glide to the aim point along the expected path, then flare.
        heading_change = abs(math.atan2(math.sin(track), math.cos(track)))
        on_final = heading_change < self.FINAL_HEADING and abs(y) < self.FINAL_OFFSET
        turn_radius = ground_speed * ground_speed / (GRAVITY * math.tan(self._bank_limit))
        # Past the turn, keep a straight final whose length grows with the turn still to fly.
        rollout_x = x + turn_radius * math.sin(min(heading_change, math.pi / 2))
        final = self.FINAL_LENGTH * min(heading_change / (math.pi / 2), 1.0) + self.FINAL_PER_OFFSET * abs(y)
        aim_x = max(self.AIM_X, min(rollout_x + final, self._aim_x_limit))
        path_to_go = turn_radius * heading_change + max(aim_x - rollout_x, 5.0)
        glide = _clip(-math.atan2(height, path_to_go), *map(math.radians, self.GLIDE_LIMITS_DEG))
        sink_glide = speed * math.sin(glide)
        sink_flare = -(height / flare_tau + flare_final_sink)
        flaring = sink_flare > sink_glide or height < self.FLARE_IDLE_HEIGHT
        climb_cmd = max(sink_glide, sink_flare)
        gamma_cmd = math.asin(_clip(climb_cmd / max(speed, 1.0), -0.9, 0.9))
        gamma = math.asin(_clip(vz / max(speed, 1.0), -1.0, 1.0))
        pitch_cmd = gamma_cmd + self._trim["alpha"] + k_gamma * (gamma_cmd - gamma)
        pitch_error = pitch_cmd - pitch
        self._pitch_integral = _clip(self._pitch_integral + pitch_error * self._dt, -0.3, 0.3)
        pitch_rate_up = -wy
        elevator = _clip(self._trim["elevator"] - self.K_PITCH * pitch_error
                         - self.K_PITCH_INTEGRAL * self._pitch_integral + self.K_PITCH_RATE * pitch_rate_up,
                         -SURFACE_LIMIT, SURFACE_LIMIT)
        target_speed = self.APPROACH_SPEED + (self._gust_speed if on_final else 0.0)
        # In turbulence the flare keeps power, until it floats past the last aim point.
        if flaring and (not self._gust_speed or x > self._aim_x_limit):
            throttle = 0.0
        else:
            weight = aero.MASS * GRAVITY
            thrust = self._trim["throttle"] * aero.MAX_THRUST + weight * math.sin(gamma_cmd)
            throttle = _clip(thrust / aero.MAX_THRUST + self.K_SPEED * (target_speed - airspeed), 0.0, 1.0)

        # Steady wind: the nose crabs into it (no sideslip) within its heading limits, which the
        # flare narrows to the runway heading (decrab); the rest is flown as a slip.
        self._decrabbed = self._decrabbed or flaring
        air_track = math.atan2(vy - self._wind[1], vx - self._wind[0])   # heading without sideslip
        slip_cmd = self.crab_heading(air_track) - air_track
        slip_cmd = math.atan2(math.sin(slip_cmd), math.cos(slip_cmd))
        slip_accel_left = self.slip_acceleration(slip_cmd, airspeed, fields['throttle'][0] * aero.MAX_THRUST)

        # Lateral: an arc tangent to the centreline while converging at a large angle, else L1.
        heading_error = math.atan2(math.sin(track), math.cos(track))   # track relative to +x
        converging = y * math.sin(track) < 0.0
        if converging and abs(heading_error) > self._arc_min_heading:
            # Lateral room left once the bank is established (rolling in takes time).
            banked = _clip(roll * math.copysign(1.0, heading_error) / self._bank_limit, 0.0, 1.0)
            room = abs(y) - ground_speed * self.ROLL_IN_TIME * (1.0 - banked) * abs(math.sin(heading_error))
            radius = max(room / (1.0 - math.cos(heading_error)), 1.0)
            accel_left = math.copysign(ground_speed * ground_speed / radius, -heading_error)
        else:
            l1 = self.GROUND_L1 if self._gust_speed and height < self.GROUND_L1_HEIGHT else self.L1
            accel_left = self._l1_acceleration(y, track, ground_speed, self._course_limits(max(airspeed, 1.0)), l1)
        # The bank also holds off the slip's side force (into-wind wing low).
        slip_bank = math.atan(slip_accel_left / GRAVITY)
        bank_cmd = _clip(-math.atan((accel_left - slip_accel_left) / GRAVITY),
                         -self._ground_bank_limit(height, slip_bank), self._ground_bank_limit(height, slip_bank))
        # Bank through a limited roll-rate command; steady roll rate is ~0.267 V delta_a (Clda / Clp).
        roll_rate_cmd = _clip(self.K_BANK * (bank_cmd - roll), -self.ROLL_RATE_LIMIT, self.ROLL_RATE_LIMIT)
        aileron = _clip(roll_rate_cmd / (0.267 * max(speed, 5.0)) + self.K_ROLL_RATE * (roll_rate_cmd - wx),
                        -SURFACE_LIMIT, SURFACE_LIMIT)
        # Sideslip of the velocity through the told (mean) air, body y left: beta > 0 is air from the right.
        air_velocity = np.array([vx, vy, vz]) - self._wind
        beta = math.asin(_clip(-self._body_lateral(air_velocity, axes)
                               / max(float(np.linalg.norm(air_velocity)), 1.0), -1.0, 1.0))
        # In a told wind a yaw damper, on the rate beyond a coordinated turn's (g sin(bank) / V, the slip's
        # bank aside), holds the nose against the weathercock moment; in calm air it would only slow the turns.
        yaw_rate_excess = wz + GRAVITY * math.sin(roll - slip_bank) / max(speed, 5.0)
        yaw_damping = self.K_YAW_RATE * yaw_rate_excess if self._wind.any() else 0.0
        rudder = _clip(self.slip_rudder(slip_cmd) + self.K_SIDESLIP * (beta - slip_cmd) + yaw_damping, -SURFACE_LIMIT, SURFACE_LIMIT)
        return np.array([aileron, -aileron, elevator, rudder, self.FLAPS, throttle])

    def _measure_wind(self, fields, axes):
        """Low-passes the horizontal wind the air data measure into the one the law flies against.

        The measurement is the ground velocity less the air-relative velocity (pitot and vanes,
        body frame; `axes` as `_body_axes` gives them) turned into the world: the mean wind plus the
        gust the aircraft is in.
        """
        measured = np.asarray(fields["velocity"], dtype=float) - self._world_from_body(fields["air_velocity"], axes)
        measured[2] = self._mean_wind[2]
        self._wind += min(self._dt / self.AIR_DATA_WIND_TAU, 1.0) * (measured - self._wind)

    def crab_heading(self, air_track):
        """The heading (rad, left of +x) the nose is held at, given the air-relative track (rad).

        Crabbed, the nose points along the air-relative velocity (no sideslip), inside the
        episode's yaw border; once the flare has begun it turns to within DECRAB_HEADING of
        the runway heading (the decrab), and the difference is flown as a sideslip.
        """
        lo, hi = self._heading_limits()
        if self._decrabbed:
            lo, hi = max(lo, -self.DECRAB_HEADING), min(hi, self.DECRAB_HEADING)
        return _clip(air_track, lo, hi)

    def slip_acceleration(self, slip, airspeed, thrust):
        """Acceleration (m/s^2) across the air-relative velocity, to the left, of a sideslip.

        Args:
          slip: sideslip, rad (> 0: air from the right, the nose left of the air-relative velocity).
          airspeed: m/s.
          thrust: N along the nose, whose part across the air-relative velocity adds to the side force.
        """
        qbar_s = 0.5 * aero.RHO * airspeed * airspeed * aero.WING_AREA
        return (-aero.CY_B * qbar_s + thrust) * math.sin(slip) / aero.MASS

    @staticmethod
    def slip_rudder(slip):
        """Rudder (rad) that holds sideslip `slip` (rad) against the weathercock moment: Cn_beta beta + Cn_dr dr = 0."""
        return -aero.CN_B / aero.CN_DR * slip

    def _ground_bank_limit(self, height, slip_bank):
        """Bank limit (rad) at `height` (m above the belly) with `slip_bank` (rad) to hold a sideslip.

        Wings come nearly level near the ground (roll within the landing limit); a sideslip may
        add its own bank, up to the roll that puts the wingtip on the ground (PX4's linear
        2 h / span, with h the wingtip's clearance).
        """
        level = self.GROUND_BANK_LIMIT + self.BANK_PER_METRE * max(height, 0.0)
        wingtip = 2.0 * (max(height, 0.0) + self.WING_CLEARANCE) / aero.WING_SPAN
        return min(self._bank_limit, level + abs(slip_bank), max(wingtip, level))

    def _course_limits(self, airspeed):
        """Courses (rad, left of +x) the L1 point may lie along: inside the episode's yaw border.

        The border holds the nose, which crabs along the air-relative velocity: the courses are
        the ground tracks of the limiting headings flown at `airspeed` (m/s) in the told wind,
        widened to keep COURSE_FLOOR (WIND_COURSE_FLOOR in a told mean wind) either side of the
        runway's (a slip makes up the rest). Into the wind those tracks converge slowly, so in a
        told wind the margin is the smaller WIND_COURSE_MARGIN.
        """
        yaw_range = getattr(self._env.task, "yaw_range", None)   # None before the first reset
        if yaw_range is None:
            return -math.pi, math.pi
        margin = self.WIND_COURSE_MARGIN if self._wind.any() else self.COURSE_MARGIN
        lo = self.ground_track(yaw_range[0] + margin, airspeed)
        hi = self.ground_track(yaw_range[1] - margin, airspeed)
        return min(lo, -self._course_floor), max(hi, self._course_floor)

    def ground_track(self, heading, airspeed):
        """Ground track (rad, left of +x) of flying `heading` (rad) at `airspeed` (m/s) without sideslip."""
        return math.atan2(airspeed * math.sin(heading) + self._wind[1], airspeed * math.cos(heading) + self._wind[0])

    def _l1_acceleration(self, y, track, ground_speed, course_limits, l1):
        """Leftward acceleration (m/s^2) towards a point l1 (m) ahead on the centreline.

        The point's bearing is held within course_limits (rad): an intercept steeper
        than the yaw border allows would end the episode before reaching the line.
        """
        ahead = math.sqrt(l1 * l1 - y * y) if abs(y) < l1 else 0.0
        bearing = _clip(math.atan2(-y, ahead), *course_limits)
        eta = bearing - track
        eta = _clip(math.atan2(math.sin(eta), math.cos(eta)), -math.pi / 2, math.pi / 2)
        return 2.0 * ground_speed * ground_speed / l1 * math.sin(eta)

    def _heading_limits(self):
        """Headings (rad, left of +x) the nose may crab to: inside the episode's yaw border."""
        yaw_range = getattr(self._env.task, "yaw_range", None)   # None before the first reset
        if yaw_range is None:
            return -math.pi, math.pi
        return yaw_range[0] + self.HEADING_BORDER_MARGIN, yaw_range[1] - self.HEADING_BORDER_MARGIN

    @staticmethod
    def _body_axes(roll, pitch, yaw):
        """The body FLU x, y and z axes in the world: the columns of R = Rz(yaw) Ry(-pitch) Rx(roll).

        Plain floats, once per command: numpy's small-array overhead would cost more than the law.
        """
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(-pitch), math.sin(-pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        return ((cy * cp, sy * cp, -sp),
                (cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr),
                (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr))

    @staticmethod
    def _world_from_body(vector, axes):
        """World components (an array) of a body-FLU vector, `axes` as `_body_axes` gives them."""
        return np.array([sum(v * axis[i] for v, axis in zip(vector, axes)) for i in range(3)])

    @staticmethod
    def _body_lateral(velocity, axes):
        """Body-FLU y component (m/s) of a world-frame velocity, `axes` as `_body_axes` gives them."""
        vx, vy, vz = velocity
        y_axis = axes[1]
        return vx * y_axis[0] + vy * y_axis[1] + vz * y_axis[2]


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    import mjland
    from mjland.evaluate import fly, summarise
    from mjland.weather import parse_turbulence
    options = flags.FLAGS
    # No image: the law flies on the state, and rendering is most of a step.
    env = mjland.load(options.task, seed=options.seed, image_pipeline=None, weather=cli.weather_from_flags())
    policy = Autopilot(env, assumed_w20=parse_turbulence(options.assumed_turbulence))
    outcomes, returns = [], []
    for _ in range(options.episodes):
        outcome, total = fly(env, policy)
        outcomes.append(outcome)
        returns.append(total)
        print(json.dumps(outcome))
    if options.episodes > 1:
        summary = summarise(outcomes, returns)
        print(json.dumps(dict(task=options.task, seed=options.seed, wind=options.wind, turbulence=options.turbulence,
                              assumed_turbulence=options.assumed_turbulence,
                              episodes=len(outcomes), landed=sum(o["landed"] for o in outcomes),
                              success_rate=summary["success_rate"],
                              paper_criterion_rate=summary["paper_criterion_rate"])))


if __name__ == "__main__":
    # Flags live here: `python -m` runs this file beside the copy that `import mjland` loads.
    flags.DEFINE_string("task", "land_case1", "Task name.")
    flags.DEFINE_integer("seed", 0, "Seed of the start draws and turbulence.")
    cli.define_weather_flags()
    flags.DEFINE_string("assumed_turbulence", None, "Fly the gust margin of this level (or W20 in m/s) in every "
                        "episode; default: the episode's own turbulence.")
    flags.DEFINE_integer("episodes", 1, "Episodes to fly; more than one also prints a summary line.", lower_bound=1)
    cli.run(main)
