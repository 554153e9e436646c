"""Tests for mjland.sim.aero (Techpod aerodynamics, body FRD) and its MuJoCo glue.

Expected values are computed by hand from the coefficients of
shared/reference/techpod-aero.md (sections 3, 4.4, 8, 9), written out as literals,
so that a flipped sign, a wrong frame or a wrong coefficient makes a test fail.
"""
import math

import numpy as np
import pytest

import mjland  # noqa: F401  (sets MUJOCO_GL before mujoco / dm_control are imported)
import mujoco
from mjland.sim import aero
from mjland.sim.physics import LandingPhysics, euler_to_quat

RHO, S, B, C = 1.18, 0.47, 2.59, 0.18
MASS, G = 2.65, 9.81
MAX_THRUST = 14.7217


def _sig(x):
    return 1.0 / (1.0 + math.exp(-x))


def _cl_cd_hand(a, beta=0.0):
    """CL, CD by hand at attached-flow alpha: 2016 ID cubic/quadratic, Stastny stall blend,
    the flat-plate blend weights (0.45, -0.25, sharpness 40; plate CD = CD(0.27) + 2 sin^2 a)
    and CD_beta2 = 0.275."""
    cl_poly = (0.21265754937121054 + 10.806028918256802 * a - 46.83235618807048 * a**2
               + 60.6017115061355 * a**3) if a >= 0 else 0.21265754937121054 + 5.5 * a
    stall = _sig(100.0 * (a - 0.257))
    cl = (1 - stall) * cl_poly + stall * (1.248 - 1.257 * a)
    plate = _sig(40.0 * (a - 0.45)) + _sig(40.0 * (-0.25 - a))
    cl = (1 - plate) * cl + plate * 2 * math.sin(a) * math.cos(a)
    cd_attached = (0.1360222353752839 - 0.6737027865815288 * a + 5.454565897195101 * a**2
                   + 0.275 * beta**2)
    cd_plate = (0.1360222353752839 - 0.6737027865815288 * 0.27 + 5.454565897195101 * 0.27**2
                + 2 * math.sin(a) ** 2)
    cd = (1 - plate) * cd_attached + plate * cd_plate
    return cl, cd


def _fm(u, v=0.0, w=0.0, p=0.0, q=0.0, r=0.0, la=0.0, ra=0.0, de=0.0, dr=0.0, df=0.0):
    return np.array(aero.forces_and_moments(u, v, w, p, q, r, la, ra, de, dr, df))


# -- 1. standstill ---------------------------------------------------------------------
def test_zero_airspeed_gives_exactly_zero_wrench():
    """No air-relative motion, no aerodynamics: even with body rates and deflected surfaces."""
    assert aero.forces_and_moments(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0) == (0.0,) * 6
    assert aero.forces_and_moments(0, 0, 0, 1.5, -2.0, 3.0, 0.3, -0.3, 0.2, -0.1, 0.35) == (0.0,) * 6


# -- 2. hand-computed wrench -----------------------------------------------------------
def test_longitudinal_wrench_matches_hand_computation():
    """At alpha = 0.05, beta = 0: wind-axis (-D, 0, -L) rotated by R_WB^T, and
    m = qbar S c (Cm0 + Cma alpha + Cmde de)."""
    a, de = 0.05, -0.02
    u, w = 12.0, 12.0 * math.tan(a)
    V2 = u * u + w * w
    qbar_s = 0.5 * 1.18 * V2 * 0.47
    cl, cd = _cl_cd_hand(a)
    lift, drag = qbar_s * cl, qbar_s * cd
    # R_WB^T (-D, 0, -L) with beta = 0.
    fx = -drag * math.cos(a) + lift * math.sin(a)
    fz = -drag * math.sin(a) - lift * math.cos(a)
    m = qbar_s * 0.18 * (0.04350075283609007 - 2.969031433251224 * a - 6.130782578239408 * de)
    got = _fm(u, 0.0, w, de=de)
    assert got[0] == pytest.approx(fx, rel=1e-9)
    assert got[2] == pytest.approx(fz, rel=1e-9)
    assert got[4] == pytest.approx(m, rel=1e-9)
    assert got[1] == 0.0 and got[3] == 0.0 and got[5] == 0.0
    # Sanity of the frame: lift points up (-z in FRD), drag slows forward flight.
    assert got[2] < 0 and fx < 0


def test_sideslip_wrench_uses_full_wind_to_body_rotation():
    """With sideslip, F_B = R_WB^T (-D, Y, -L), R_WB from reference 4.1 item 8; roll and yaw
    moments are body-axis Cl_beta beta and Cn_beta beta (weathercock: Cn_beta > 0)."""
    u, v, w = 11.0, 2.0, 1.5
    V = math.sqrt(u * u + v * v + w * w)
    a, b = math.atan2(w, u), math.asin(v / V)
    qbar_s = 0.5 * 1.18 * V**2 * 0.47
    cl, cd = _cl_cd_hand(a, b)
    f_wind = np.array([-qbar_s * cd, qbar_s * -0.30733083402856576 * b, -qbar_s * cl])
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    r_wb = np.array([[ca * cb, sb, sa * cb], [-ca * sb, cb, -sa * sb], [-sa, 0.0, ca]])
    f_body = r_wb.T @ f_wind
    l = qbar_s * 2.59 * (-0.015418674046030131 * b)
    n = qbar_s * 2.59 * (0.04298678677855357 * b)
    got = _fm(u, v, w)
    np.testing.assert_allclose(got[:3], f_body, rtol=1e-9, atol=1e-9 * np.linalg.norm(f_body))
    assert got[3] == pytest.approx(l, rel=1e-9)
    assert got[5] == pytest.approx(n, rel=1e-9)
    assert got[1] < 0          # side force opposes the rightward sideslip
    assert got[5] > 0          # nose yaws right, into the relative wind


# -- 3. trim ---------------------------------------------------------------------------
TRIM_TABLE = [  # V m/s, alpha deg, throttle, elevator deg (reference 4.4) and its rounding
    (10.0, 6.47, 0.245, -2.7, 0.05),
    (12.0, 2.88, 0.315, -1.0, 0.05),
    (15.0, 1.17, 0.528, -0.16, 0.005),
]


@pytest.mark.parametrize("V, alpha_deg, throttle, elevator_deg, elevator_tol", TRIM_TABLE)
def test_level_trim_reproduces_reference_table(V, alpha_deg, throttle, elevator_deg, elevator_tol):
    """level_trim matches the reference trim table within its printed rounding."""
    trim = aero.level_trim(V)
    assert math.degrees(trim["alpha"]) == pytest.approx(alpha_deg, abs=0.005)
    assert trim["pitch"] == trim["alpha"]
    assert trim["throttle"] == pytest.approx(throttle, abs=0.0005)
    assert math.degrees(trim["elevator"]) == pytest.approx(elevator_deg, abs=elevator_tol)


@pytest.mark.parametrize("V, alpha_deg, throttle, elevator_deg, elevator_tol", TRIM_TABLE)
def test_lift_balances_weight_at_reference_trim(V, alpha_deg, throttle, elevator_deg, elevator_tol):
    """At the tabulated trim, cubic lift + T sin(alpha) = m g (2.65 kg) within 0.5 %, by hand
    and through forces_and_moments (thrust along body x)."""
    a = math.radians(alpha_deg)
    thrust = 14.7217 * throttle
    lift = 0.5 * 1.18 * V**2 * 0.47 * (0.2127 + 10.806 * a - 46.8324 * a**2 + 60.6017 * a**3)
    assert lift + thrust * math.sin(a) == pytest.approx(2.65 * 9.81, rel=0.005)
    # The module's body force at that state, plus thrust, supports the weight vertically.
    fx, _, fz, _, _, _ = _fm(V * math.cos(a), 0.0, V * math.sin(a), de=math.radians(elevator_deg))
    # Level flight, pitch = alpha: world up = -(body z) cos(a) + (body x) sin(a).
    up = -fz * math.cos(a) + (fx + thrust) * math.sin(a)
    assert up == pytest.approx(2.65 * 9.81, rel=0.005)


# -- 4. control signs --------------------------------------------------------------------
V_TEST = 12.0
QBAR_S = 0.5 * 1.18 * V_TEST**2 * 0.47


def test_positive_elevator_pitches_nose_down():
    """Trailing edge down elevator: m decreases by qbar S c Cmde de (Cmde = -6.1308)."""
    dm = _fm(V_TEST, de=0.1)[4] - _fm(V_TEST)[4]
    assert dm < 0
    assert dm == pytest.approx(QBAR_S * 0.18 * -6.130782578239408 * 0.1, rel=1e-9)


def test_differential_aileron_rolls_right():
    """left +0.1, right -0.1 (delta_a = 0.1): l = qbar S b 0.057 delta_a > 0 (right wing down),
    with no change in lift (symmetric sum is zero)."""
    got = _fm(V_TEST, la=0.1, ra=-0.1)
    assert got[3] > 0
    assert got[3] == pytest.approx(QBAR_S * 2.59 * 0.057 * 0.1, rel=1e-9)
    np.testing.assert_allclose(got[[0, 1, 2, 4]], _fm(V_TEST)[[0, 1, 2, 4]], rtol=1e-12)
    assert _fm(V_TEST, la=-0.1, ra=0.1)[3] == pytest.approx(-got[3], rel=1e-12)


def test_positive_rudder_yaws_nose_right():
    """Trailing edge right rudder: n = qbar S b 0.06 dr > 0 (nose right)."""
    dr = 0.15
    got = _fm(V_TEST, dr=dr)
    assert got[5] > 0
    assert got[5] == pytest.approx(QBAR_S * 2.59 * 0.06 * dr, rel=1e-9)


def test_flaps_add_substantial_lift_and_drag():
    """Flaps down: dCL = 1.019 df (2019 ID), > 0.3 at 0.35 rad (not the RotorS 0.0073/rad),
    dCD = 0.0899 df + 0.508 df^2 (to the 1e-5 flat-plate blend weight at this alpha), and more lift / more drag."""
    a, df = 0.05, 0.35
    d_cl = aero.lift_coefficient(a, flaps=df) - aero.lift_coefficient(a)
    d_cd = aero.drag_coefficient(a, flaps=df) - aero.drag_coefficient(a)
    assert d_cl > 0.3
    assert d_cl == pytest.approx(1.019 * df, rel=1e-4)
    assert d_cd == pytest.approx(0.0899 * df + 0.508 * df**2, rel=1e-4)
    u, w = V_TEST * math.cos(a), V_TEST * math.sin(a)
    f0, f1 = _fm(u, 0.0, w), _fm(u, 0.0, w, df=df)
    lift = lambda f: f[0] * math.sin(a) - f[2] * math.cos(a)     # noqa: E731
    drag = lambda f: -(f[0] * math.cos(a) + f[2] * math.sin(a))  # noqa: E731
    assert lift(f1) - lift(f0) == pytest.approx(QBAR_S * 1.019 * df, rel=1e-4)
    assert drag(f1) - drag(f0) == pytest.approx(QBAR_S * (0.0899 * df + 0.508 * df**2), rel=1e-4)


# -- 5. rate damping ---------------------------------------------------------------------
def test_rate_damping_signs_and_values():
    """p > 0 gives l < 0 (Clp), q > 0 gives m < 0 (Cmq), r > 0 gives n < 0 (Cnr), with the
    dimensional values qbar S b C p b/(2V) etc.; plus the cross terms Cnp and Clr."""
    V, rate = V_TEST, 0.5
    base = _fm(V)
    dp, dq, dr = _fm(V, p=rate) - base, _fm(V, q=rate) - base, _fm(V, r=rate) - base
    p_hat = rate * 2.59 / (2 * V)
    q_hat = rate * 0.18 / (2 * V)
    r_hat = rate * 2.59 / (2 * V)
    assert dp[3] < 0 and dq[4] < 0 and dr[5] < 0
    assert dp[3] == pytest.approx(QBAR_S * 2.59 * -0.16469248439260883 * p_hat, rel=1e-9)
    assert dp[5] == pytest.approx(QBAR_S * 2.59 * -0.08385258117701741 * p_hat, rel=1e-9)
    assert dq[4] == pytest.approx(QBAR_S * 0.18 * -106.1541153861787 * q_hat, rel=1e-9)
    assert dr[5] == pytest.approx(QBAR_S * 2.59 * -0.08267849899844185 * r_hat, rel=1e-9)
    assert dr[3] == pytest.approx(QBAR_S * 2.59 * 0.011685053172522475 * r_hat, rel=1e-9)
    np.testing.assert_array_equal(dp[:3], 0.0)   # rates do not change the force


# -- 6. energy ---------------------------------------------------------------------------
def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    vel = rng.uniform(-20, 20, (n, 3))
    rates = rng.uniform(-3, 3, (n, 3))
    defl = rng.uniform(-0.35, 0.35, (n, 5))
    return vel, rates, defl


def test_aerodynamic_force_never_adds_energy():
    """F . v_air <= 0 for any state: drag opposes the air-relative velocity, lift and side
    force are perpendicular to it (tolerance 1e-9 |F||v|)."""
    vel, rates, defl = _random_states(3000)
    for (u, v, w), (p, q, r), d in zip(vel, rates, defl):
        f = _fm(u, v, w, p, q, r, *d)[:3]
        power = f @ np.array([u, v, w])
        assert power <= 1e-9 * np.linalg.norm(f) * math.sqrt(u * u + v * v + w * w)


def test_rate_damping_moment_dissipates_rotational_energy():
    """The rate-dependent part of the moment does negative work: (M(p,q,r) - M(0)) . (p,q,r) <= 0
    (Clp, Cmq, Cnr < 0 and the Clr/Cnp cross terms are small enough)."""
    vel, rates, defl = _random_states(3000, seed=1)
    for (u, v, w), (p, q, r), d in zip(vel, rates, defl):
        dm = _fm(u, v, w, p, q, r, *d)[3:] - _fm(u, v, w, 0, 0, 0, *d)[3:]
        assert dm @ np.array([p, q, r]) <= 1e-12


# -- 7. bounded coefficients -------------------------------------------------------------
ALPHAS = np.arange(-math.pi, math.pi, 0.001)


def test_lift_coefficient_bounded_and_continuous():
    """CL stays in [-1.5, 1.5] for any alpha, has no jumps > 0.05 per mrad, is below the cubic's
    CL_max 0.994 past stall and is not the cubic's -1.40 at alpha = -0.1."""
    for flaps in (0.0, 0.35, -0.35):
        cl = np.array([aero.lift_coefficient(a, flaps) for a in ALPHAS])
        assert np.all(np.abs(cl) <= 1.5)
        assert np.max(np.abs(np.diff(cl))) < 0.05
    assert aero.lift_coefficient(0.30) < 0.99
    assert aero.lift_coefficient(-0.1) > -1.0
    assert aero.lift_coefficient(-0.1) == pytest.approx(0.2127 + 5.5 * -0.1, abs=1e-3)
    # Flat plate far beyond stall: CL ~ 2 sin(a) cos(a).
    assert aero.lift_coefficient(math.radians(60)) == pytest.approx(math.sin(math.radians(120)), abs=1e-3)


def test_drag_coefficient_positive_and_continuous():
    """CD > 0 everywhere (at least the polynomial minimum 0.115) and continuous."""
    cd = np.array([aero.drag_coefficient(a) for a in ALPHAS])
    assert cd.min() >= 0.115
    assert np.max(np.abs(np.diff(cd))) < 0.05


def test_drag_coefficient_bounded_by_flat_plate():
    """CD <= 2.6 for any alpha (flat plate 2 sin^2 alpha on top of CD(0.27) = 0.352)."""
    cd = np.array([aero.drag_coefficient(a) for a in ALPHAS])
    assert cd.max() <= 2.6


# -- 8. low-speed fade -------------------------------------------------------------------
def test_low_speed_fade():
    """Below 2 m/s the wrench is scaled by the smoothstep 3s^2 - 2s^3 (s = V/2): half at
    1 m/s, continuous and increasing; from 2 m/s on the full model applies."""
    a = 0.05
    cl, cd = _cl_cd_hand(a)

    def ratio(V):
        f = _fm(V * math.cos(a), 0.0, V * math.sin(a))[:3]
        return np.linalg.norm(f) / (0.5 * 1.18 * V**2 * 0.47 * math.hypot(cl, cd))

    assert ratio(1.0) == pytest.approx(0.5, rel=1e-9)
    assert ratio(1.0) <= 0.5 + 1e-12
    for V in (0.2, 0.5, 1.5, 1.9):
        s = V / 2
        assert ratio(V) == pytest.approx(3 * s**2 - 2 * s**3, rel=1e-9)
    for V in (2.0, 2.5, 5.0, 12.0, 30.0):
        assert ratio(V) == pytest.approx(1.0, rel=1e-9)
    speeds = np.linspace(0.001, 3.0, 3000)
    mags = np.array([np.linalg.norm(_fm(V * math.cos(a), 0.0, V * math.sin(a))) for V in speeds])
    assert np.all(np.diff(mags) > 0)
    assert ratio(2.0 - 1e-7) == pytest.approx(1.0, abs=1e-6)


# -- 9. MuJoCo integration ---------------------------------------------------------------
@pytest.fixture
def physics():
    return LandingPhysics.from_scene()


def _set_state(physics, position, euler, velocity, rates=(0, 0, 0), surfaces=(0, 0, 0, 0, 0),
               throttle=0.0):
    """Free-joint state (world linear, body FLU angular velocity), surfaces held by ctrl."""
    model = physics.model
    with physics.reset_context():
        physics.data.qpos[0:3] = position
        physics.data.qpos[3:7] = euler_to_quat(*euler)
        physics.data.qvel[:] = 0.0
        physics.data.qvel[0:3] = velocity
        physics.data.qvel[3:6] = rates
        for name, value in zip(("left_aileron", "right_aileron", "elevator", "rudder", "flaps"), surfaces):
            physics.data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
        physics.data.qpos[model.jnt_qposadr[model.joint("right_flap").id]] = surfaces[4]
        physics.data.act[0] = throttle
        physics.data.ctrl[:] = (*surfaces, throttle)


def _quat_to_matrix(w, x, y, z):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_trimmed_level_flight_holds_height_and_speed(physics):
    """At the 10 m/s trim (pitch = alpha, trim throttle and elevator) the simulated aircraft
    keeps height within 0.1 m and speed within 0.1 m/s for 2 s."""
    trim = aero.level_trim(10.0)
    _set_state(physics, (0, 0, 30), (0, trim["pitch"], 0), (10, 0, 0),
               surfaces=(0, 0, trim["elevator"], 0, 0), throttle=trim["throttle"])
    z0 = physics.height()
    for _ in range(500):
        physics.step(1)
        assert abs(physics.height() - z0) < 0.1
        assert abs(np.linalg.norm(physics.velocity()) - 10.0) < 0.1
    assert float(physics.data.time) == pytest.approx(2.0)


def test_applied_wrench_is_frd_aero_rotated_to_world(physics):
    """xfrc_applied = R (FLU of forces_and_moments(FRD air velocity, FRD rates, surfaces)),
    for a rolled, yawed, pitched state with wind, rates and all surfaces deflected."""
    surfaces = (0.1, -0.05, 0.03, 0.08, 0.2)
    _set_state(physics, (0, 0, 30), (math.radians(20), math.radians(5), math.radians(40)),
               (11.0, 3.0, -1.0), rates=(0.3, -0.2, 0.4), surfaces=surfaces, throttle=0.3)
    physics.wind = (2.0, -1.5, 0.5)
    model, data = physics.model, physics.data
    rot = _quat_to_matrix(*data.qpos[3:7])
    v_air = rot.T @ (data.qvel[0:3] - np.array(physics.wind))   # body FLU
    w = data.qvel[3:6].copy()                                     # body FLU
    defl = [data.qpos[model.jnt_qposadr[model.joint(n).id]]
            for n in ("left_aileron", "right_aileron", "elevator", "rudder", "flaps")]
    fx, fy, fz, l, m, n = aero.forces_and_moments(v_air[0], -v_air[1], -v_air[2],
                                                  w[0], -w[1], -w[2], *defl)
    expected = np.concatenate([rot @ [fx, -fy, -fz], rot @ [l, -m, -n]])
    assert np.linalg.norm(expected[:3]) > 10.0   # a meaningful wrench
    physics.step(1)
    got = data.xfrc_applied[model.body("techpod").id]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_unpowered_glide_loses_energy_monotonically(physics):
    """Zero throttle, elevator trimmed: total mechanical energy (MuJoCo kinetic + potential)
    decreases at every substep over 2 s."""
    trim = aero.level_trim(12.0)
    physics.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    _set_state(physics, (0, 0, 40), (0, trim["pitch"], 0), (12, 0, 0),
               surfaces=(0, 0, trim["elevator"], 0, 0), throttle=0.0)
    energy = [float(np.sum(physics.data.energy))]
    for _ in range(500):
        physics.step(1)
        energy.append(float(np.sum(physics.data.energy)))
    assert not physics.in_contact()
    assert np.all(np.diff(energy) < 0)
    # Roughly drag power: D V ~ 4.6 N x 12 m/s over 2 s is ~100 J.
    assert 30.0 < energy[0] - energy[-1] < 200.0
