"""Analytic spatial currents w(q, t): each field against its definition, its speed bound over and beyond Q, its
validation, and the integrator (compiled and numpy) against an independent solver of the 3-DOF ODE of
docs/model.md §3 with the current felt at the vessel.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, optimize

from flowcov_env import core
from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.currents import (
    ConstantCurrent,
    CurrentField,
    DoubleGyre,
    ExponentialCurrent,
    FrozenUniformCurrent,
    GaussMarkovCurrent,
    Island,
    LambOseenVortex,
    RotaryTidalCurrent,
    ShearFlow,
    TidalStream,
    ZeroCurrent,
)
from flowcov_env.partition import MetricConfig
from flowcov_env.scenarios import make_scenario
from flowcov_env.validation import FieldTypeError, FieldValueError
from flowcov_env.vessel import CYBERSHIP2

NO_STATE = np.zeros((0,))
REGION = (0.0, 60.0, 0.0, 60.0)

FIELDS = {
    "gyre": DoubleGyre(amplitude=0.25, epsilon=0.25, period=120.0, region=(-10.0, 70.0, 5.0, 45.0)),
    "gyre-square": DoubleGyre(amplitude=0.2, epsilon=0.1, period=300.0, region=REGION),
    "vortex": LambOseenVortex(centre=(25.0, 35.0), circulation=-30.0, core_radius=8.0, background=(0.05, -0.03)),
    "jet": ShearFlow(speed=0.4, centre_y=20.0, half_width=12.0, profile="jet", background=(-0.1, 0.05)),
    "shear-layer": ShearFlow(speed=-0.3, centre_y=30.0, half_width=6.0, profile="tanh", background=(0.02, 0.04)),
    "tide": TidalStream(mean=-0.1, amplitude=0.3, period=200.0, wavelength=90.0, direction=0.6, phase=0.3),
    "tide-across": TidalStream(
        mean=0.05, amplitude=0.2, period=150.0, wavelength=70.0, direction=0.2, wave_direction=0.2 + math.pi / 2
    ),
}
#: Islands cut out of analytic flows: the compiled integrator has the cut-off too (FIELD_ISLAND).
ISLANDS = {
    "island-tide": Island(flow=FIELDS["tide"], centre=(30.0, 20.0), radius=9.0),
    "island-vortex": Island(flow=FIELDS["vortex"], centre=(40.0, 30.0), radius=6.0),
}
DIVERGENCE_FREE = ["gyre", "gyre-square", "vortex", "jet", "shear-layer", "tide-across"]


def _points(rng: np.random.Generator, count: int, spread: float = 3.0) -> np.ndarray:
    """Points over Q and up to ``spread`` sides beyond it, (count, 2) m."""
    return rng.uniform(-spread * 60.0, (1.0 + spread) * 60.0, size=(count, 2))


def _finite_difference(function, points: np.ndarray, axis: int, step: float = 1e-4) -> np.ndarray:
    offset = np.zeros(2)
    offset[axis] = step
    return (function(points + offset) - function(points - offset)) / (2.0 * step)


# ------------------------------------------------------------------------------------------ the definitions


def test_double_gyre_is_the_curl_of_its_stream_function():
    rng = np.random.default_rng(0)
    points = _points(rng, 4000)
    for name in ("gyre", "gyre-square"):
        field = FIELDS[name]
        for t in (0.0, 17.0, 0.25 * field.period, 123.4):

            def psi(p, t=t, field=field):
                return field.stream_function(NO_STATE, p, t)

            w = field.velocity(NO_STATE, points, t)
            np.testing.assert_allclose(w[:, 0], -_finite_difference(psi, points, 1), atol=1e-8)
            np.testing.assert_allclose(w[:, 1], _finite_difference(psi, points, 0), atol=1e-8)


def test_double_gyre_is_shaddens_on_the_unit_domain():
    """On Q = [0, 2] × [0, 1] m the field is Shadden's u = −πA_S sin(πf) cos(πy), v = πA_S cos(πf) sin(πy) ∂f/∂x."""
    a_s, eps, omega = 0.1, 0.25, 2.0 * math.pi / 10.0
    field = DoubleGyre(amplitude=math.pi * a_s, epsilon=eps, period=10.0, region=(0.0, 2.0, 0.0, 1.0))
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 2, 500), rng.uniform(0, 1, 500)
    for t in (0.0, 1.3, 2.5, 7.7):
        a, b = eps * math.sin(omega * t), 1 - 2 * eps * math.sin(omega * t)
        f, df = a * x**2 + b * x, 2 * a * x + b
        expected = np.stack(
            [
                -math.pi * a_s * np.sin(math.pi * f) * np.cos(math.pi * y),
                math.pi * a_s * np.cos(math.pi * f) * np.sin(math.pi * y) * df,
            ],
            axis=-1,
        )
        np.testing.assert_allclose(field.velocity(NO_STATE, np.stack([x, y], -1), t), expected, atol=1e-15)


@pytest.mark.parametrize("name", DIVERGENCE_FREE)
def test_divergence_free_fields(name):
    field = FIELDS[name]
    points = _points(np.random.default_rng(2), 3000)
    for t in (0.0, 40.0, 77.7):

        def w(p, k, t=t):
            return field.velocity(NO_STATE, p, t)[:, k]

        divergence = _finite_difference(lambda p: w(p, 0), points, 0) + _finite_difference(lambda p: w(p, 1), points, 1)
        np.testing.assert_allclose(divergence, 0.0, atol=1e-8)


def test_lamb_oseen_swirl_profile_limit_and_peak():
    field = FIELDS["vortex"]
    centre, background, gamma, rc = np.array(field.centre), np.array(field.background), -30.0, 8.0
    radius = np.concatenate([np.geomspace(1e-9, 1e3, 400), [0.5 * rc, rc, 3 * rc]])
    angle = np.random.default_rng(3).uniform(-math.pi, math.pi, radius.size)
    radial = np.stack([np.cos(angle), np.sin(angle)], -1)
    tangent = np.stack([-np.sin(angle), np.cos(angle)], -1)
    w = field.velocity(NO_STATE, centre + radius[:, None] * radial, 5.0) - background
    v_theta = gamma / (2 * math.pi * radius) * -np.expm1(-(radius**2) / rc**2)
    np.testing.assert_allclose(np.sum(w * tangent, -1), v_theta, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(np.sum(w * radial, -1), 0.0, atol=1e-15)
    np.testing.assert_allclose(field.swirl_speed(radius), v_theta, rtol=1e-10, atol=1e-15)
    # r → 0: solid-body rotation Γ r/(2π r_c²), and exactly 0 (no NaN) at the centre
    small = radius < 1e-6
    np.testing.assert_allclose(v_theta[small], gamma * radius[small] / (2 * math.pi * rc**2), rtol=1e-12)
    np.testing.assert_array_equal(field.velocity(NO_STATE, centre[None], 0.0), background[None])
    # the peak: where and how high, against a numerical maximisation
    best = optimize.minimize_scalar(
        lambda r: -abs(field.swirl_speed(r)), bounds=(0.1 * rc, 5 * rc), method="bounded", options={"xatol": 1e-10}
    )
    assert field.peak_radius == pytest.approx(best.x, rel=1e-6)
    assert field.peak_radius == pytest.approx(1.12091 * rc, rel=1e-5)
    assert field.peak_swirl_speed == pytest.approx(-best.fun, rel=1e-12)
    assert field.peak_swirl_speed == pytest.approx(0.638173 * abs(gamma) / (2 * math.pi * rc), rel=1e-6)


def test_shear_profiles():
    jet, layer = FIELDS["jet"], FIELDS["shear-layer"]
    y = np.linspace(-100, 150, 2001)
    points = np.stack([np.full_like(y, 13.0), y], -1)
    eta = (y - 20.0) / 12.0
    expected = 0.4 * np.clip(1 - eta**2, 0, None) - 0.1
    np.testing.assert_allclose(jet.velocity(NO_STATE, points, 0.0)[:, 0], expected, atol=1e-15)
    np.testing.assert_allclose(jet.velocity(NO_STATE, points, 0.0)[:, 1], 0.05)
    assert jet.along_speed(20.0) == pytest.approx(0.4) and jet.along_speed(32.0) == 0.0 and jet.along_speed(-50) == 0
    np.testing.assert_allclose(
        layer.velocity(NO_STATE, points, 3.0)[:, 0], 0.02 - 0.3 * np.tanh((y - 30) / 6), atol=1e-15
    )
    # steady, and independent of x
    shifted = points + [250.0, 0.0]
    np.testing.assert_array_equal(layer.velocity(NO_STATE, shifted, 99.0), layer.velocity(NO_STATE, points, 3.0))


def test_tidal_stream_phase_travels_across_the_region():
    field = FIELDS["tide"]
    axis = np.array([math.cos(0.6), math.sin(0.6)])
    rng = np.random.default_rng(4)
    q, t = rng.uniform(-50, 110, size=(300, 2)), rng.uniform(0, 1000, size=300)
    omega, k = 2 * math.pi / 200.0, 2 * math.pi / 90.0 * axis
    expected = (-0.1 + 0.3 * np.cos(omega * t - q @ k + 0.3))[:, None] * axis
    w = field.velocity(np.zeros((300, 0)), q[:, None, :], t)[:, 0]
    np.testing.assert_allclose(w, expected, atol=1e-15)
    # half a wavelength downstream the tide runs in opposite phase; a crest moves at λ/period
    tidal = field.along_speed(NO_STATE, q, 40.0) + 0.1
    opposite = field.along_speed(NO_STATE, q + 45.0 * axis, 40.0) + 0.1
    np.testing.assert_allclose(opposite, -tidal, atol=1e-14)
    later = field.along_speed(NO_STATE, q + 30.0 * axis, 40.0 + 30.0 * 200.0 / 90.0)
    np.testing.assert_allclose(later, tidal - 0.1, atol=1e-14)
    # a wave along the stream is not divergence-free: ∇·w = A |k| sin(ωt − k·q + φ₀)
    divergence = sum(_finite_difference(lambda p, j=j: field.velocity(NO_STATE, p, 40.0)[:, j], q, j) for j in range(2))
    np.testing.assert_allclose(divergence, 0.3 * (2 * math.pi / 90) * np.sin(omega * 40.0 - q @ k + 0.3), atol=1e-8)


@pytest.mark.parametrize("name", list(FIELDS))
def test_copies_keep_their_own_clocks(name):
    field = FIELDS[name]
    rng = np.random.default_rng(5)
    points, t = _points(rng, 3 * 7).reshape(3, 7, 2), np.array([0.0, 31.0, 250.5])
    batched = field.velocity(np.zeros((3, 0)), points, t)
    assert batched.shape == (3, 7, 2)
    for b in range(3):
        np.testing.assert_array_equal(batched[b], field.velocity(NO_STATE, points[b], t[b]))


@pytest.mark.parametrize("name", list(FIELDS))
def test_max_speed_bounds_the_field_over_and_beyond_q(name):
    field = FIELDS[name]
    rng = np.random.default_rng(6)
    horizon = 400.0
    points = np.concatenate([_points(rng, 20000, spread=5.0), rng.uniform(0, 60, (20000, 2))])
    times = rng.uniform(0, horizon, points.shape[0])
    speeds = np.hypot(*np.moveaxis(field.velocity(np.zeros((points.shape[0], 0)), points[:, None], times)[:, 0], -1, 0))
    bound = field.max_speed(horizon)
    assert speeds.max() <= bound * (1 + 1e-12)
    assert speeds.max() >= 0.97 * bound, "the bound should be tight"


def test_double_gyre_bound_is_attained_at_a_wall():
    field = FIELDS["gyre"]  # H/L = 1: the bound is A·(1 + 2ε) at the left wall's midpoint when sin ωt = −1
    t = 0.75 * field.period
    w = field.velocity(NO_STATE, np.array([[-10.0, 25.0]]), t)
    assert np.hypot(*w[0]) == pytest.approx(field.max_speed(1e9), rel=1e-12)
    assert field.max_speed(1e9) == pytest.approx(0.25 * 1.5)
    assert field.max_speed(0.0) == pytest.approx(0.25)  # at t = 0 the walls stand still


# ------------------------------------------------------------------------------------------ the interface


def test_uniform_flags():
    for current in (
        ZeroCurrent(),
        ConstantCurrent((0.1, 0.2)),
        ExponentialCurrent(),
        RotaryTidalCurrent(),
        GaussMarkovCurrent(),
        FrozenUniformCurrent(),
    ):
        assert current.is_uniform
    for current in FIELDS.values():
        assert not current.is_uniform and current.state_size == 0
        assert current.initial_state(np.random.default_rng(0)).shape == (0,)


@pytest.mark.parametrize("name", list(FIELDS))
def test_a_spatial_field_has_no_uniform_velocity_nor_drift(name):
    field = FIELDS[name]
    label = type(field).__name__
    with pytest.raises(NotImplementedError, match=rf"^{label} is a spatially varying current.*metric kind 'reach'"):
        field.uniform_velocity(NO_STATE, 0.0)
    with pytest.raises(NotImplementedError, match=rf"^{label} is a spatially varying current.*metric kind 'reach'"):
        field.displacement(NO_STATE, 0.0, np.array([1.0]))


@pytest.mark.parametrize(
    ("cls", "overrides", "error", "message"),
    [
        (DoubleGyre, {"epsilon": 0.6}, FieldValueError, r"DoubleGyre\.epsilon must be in \[0, 0\.5\]"),
        (DoubleGyre, {"amplitude": -0.1}, FieldValueError, r"DoubleGyre\.amplitude must be ≥ 0"),
        (DoubleGyre, {"period": 0.0}, FieldValueError, r"DoubleGyre\.period must be > 0"),
        (DoubleGyre, {"region": (0.0, 0.0, 0.0, 1.0)}, FieldValueError, r"DoubleGyre\.region must be"),
        (DoubleGyre, {"amplitude": math.nan}, FieldValueError, r"DoubleGyre\.amplitude must be a finite number"),
        (DoubleGyre, {"region": (0.0, 1.0, 2.0)}, FieldValueError, r"DoubleGyre\.region must be a sequence of 4"),
        (LambOseenVortex, {"core_radius": 0.0}, FieldValueError, r"LambOseenVortex\.core_radius must be > 0"),
        (LambOseenVortex, {"circulation": math.inf}, FieldValueError, r"LambOseenVortex\.circulation must be a finite"),
        (LambOseenVortex, {"centre": (1.0, math.nan)}, FieldValueError, r"LambOseenVortex\.centre\[1\] must be"),
        (LambOseenVortex, {"background": "east"}, FieldTypeError, r"LambOseenVortex\.background must be"),
        (ShearFlow, {"half_width": -1.0}, FieldValueError, r"ShearFlow\.half_width must be > 0"),
        (ShearFlow, {"profile": "parabolic"}, FieldValueError, r"ShearFlow\.profile must be one of \('jet', 'tanh'\)"),
        (ShearFlow, {"speed": math.inf}, FieldValueError, r"ShearFlow\.speed must be a finite number"),
        (TidalStream, {"wavelength": 0.0}, FieldValueError, r"TidalStream\.wavelength must be > 0"),
        (TidalStream, {"amplitude": -0.2}, FieldValueError, r"TidalStream\.amplitude must be ≥ 0"),
        (TidalStream, {"period": math.nan}, FieldValueError, r"TidalStream\.period must be a finite number"),
        (TidalStream, {"wave_direction": "north"}, FieldTypeError, r"TidalStream\.wave_direction must be None or"),
    ],
)
def test_validation_names_the_field(cls, overrides, error, message):
    with pytest.raises(error, match=message):
        cls(**overrides)


def test_time_scales_the_physics_step_must_resolve():
    with pytest.raises(FieldValueError, match=r"DoubleGyre\.period must be ≥ 2 × the physics step"):
        DoubleGyre(period=0.3).require_resolved_by(0.25)
    DoubleGyre(period=0.3, epsilon=0.0).require_resolved_by(0.25)  # steady: the period does not matter
    with pytest.raises(FieldValueError, match=r"TidalStream\.period must be ≥ 2 × the physics step"):
        TidalStream(period=0.4).require_resolved_by(0.25)


# ------------------------------------------------------------------------------------------ the integrator


def _scenario(current: CurrentField, **overrides):
    """A Euclidean scenario with ``current`` (set past the scenario's checks while they assume a uniform current)."""
    config = make_scenario("default", metric=MetricConfig(kind="euclidean"), **overrides)
    try:
        return dataclasses.replace(config, current=current)
    except NotImplementedError:
        object.__setattr__(config, "current", current)
        return config


KERNEL_MODES = [True, False] if HAVE_NUMBA else [False]


def _run(model: core.StepModel, eta0, nu0, thrust, periods: int, t0: float = 0.0):
    """``periods`` control periods of :func:`core.integrate` for one copy from (eta0, nu0), thrust (n, 2) in [−1, 1]."""
    n = eta0.shape[0]
    eta, nu = eta0[None].copy(), nu0[None].copy()
    coefficients = np.broadcast_to(model.config.vessel.coefficients, (1, n, 6)).copy()
    t = np.array([t0])
    for _ in range(periods):
        eta, nu, _, bad = core.integrate(model, eta, nu, coefficients, thrust[None], np.zeros((1, 0)), t)
        assert not bad.any()
        t = t + model.config.control_period
    return eta[0], nu[0]


def _reference(w, eta0, nu0, tau, duration: float, t0: float = 0.0):
    """The 3-DOF ODE of docs/model.md §3 with the current w(x, y, t) felt at the vessel, by scipy (DOP853)."""
    m_u, m_v, m_r, d_u, d_v, d_r = 25.8, 33.8, 2.76, 0.72, 0.86, 1.90  # CyberShip II, as written in §3

    def rates(t, state):
        x, y, psi, u, v, r = state
        wx, wy = w(x, y, t)
        return [
            u * math.cos(psi) - v * math.sin(psi) + wx,
            u * math.sin(psi) + v * math.cos(psi) + wy,
            r,
            (tau[0] + m_v * v * r - d_u * u) / m_u,
            (-m_u * u * r - d_v * v) / m_v,
            (tau[1] + (m_u - m_v) * u * v - d_r * r) / m_r,
        ]

    solution = integrate.solve_ivp(
        rates, (t0, t0 + duration), np.concatenate([eta0, nu0]), method="DOP853", rtol=1e-12, atol=1e-12
    )
    assert solution.success
    return solution.y[:3, -1], solution.y[3:, -1]


def _vortex_w(x, y, t):
    """Γ = 40 m²/s, r_c = 6 m about (30, 30), written from v_θ(r) = Γ/(2πr)(1 − e^{−r²/r_c²})."""
    dx, dy = x - 30.0, y - 30.0
    r = math.hypot(dx, dy)
    v_theta = 40.0 / (2 * math.pi * r) * (1 - math.exp(-(r**2) / 36.0))
    return -v_theta * dy / r, v_theta * dx / r


def _gyre_w(x, y, t):
    """Shadden's double gyre on Q = [0, 60]² m: x' = x/30, y' = y/60, A = 0.2 m/s, ε = 0.25, period 100 s."""
    xs, ys, s = x / 30.0, y / 60.0, math.sin(2 * math.pi * t / 100.0)
    a, b = 0.25 * s, 1 - 0.5 * s
    f, df = a * xs**2 + b * xs, 2 * a * xs + b
    psi_scale = 0.2 * 60.0 / math.pi  # ψ = (A·H/π) sin(πf) sin(πy')
    u = -psi_scale * math.sin(math.pi * f) * math.cos(math.pi * ys) * math.pi / 60.0
    v = psi_scale * math.cos(math.pi * f) * math.sin(math.pi * ys) * df * math.pi / 30.0
    return u, v


@pytest.mark.parametrize("kernels", KERNEL_MODES, ids=lambda k: "compiled" if k else "numpy")
def test_a_drifting_vessel_circles_a_steady_vortex(kernels):
    field = LambOseenVortex(centre=(30.0, 30.0), circulation=40.0, core_radius=6.0)
    model = core.StepModel(_scenario(field), use_kernels=kernels)
    eta0 = np.array([[42.0, 30.0, 0.3], [30.0, 25.0, -1.0], [33.0, 32.0, 2.0]])
    eta, nu = _run(model, eta0, np.zeros((3, 3)), np.zeros((3, 2)), periods=200)
    np.testing.assert_array_equal(nu, 0.0)  # at rest in the water: it drifts
    for i in range(3):
        expected, _ = _reference(_vortex_w, eta0[i], np.zeros(3), (0.0, 0.0), 200.0)
        radius = math.hypot(*(eta0[i, :2] - 30.0))
        assert np.hypot(*(eta[i, :2] - expected[:2])) <= 1e-6 * radius
        # a circle about the centre, at the angular rate v_θ(r)/r
        assert math.hypot(*(eta[i, :2] - 30.0)) == pytest.approx(radius, rel=1e-6)
        turned = float(field.swirl_speed(radius)) / radius * 200.0
        start = math.atan2(eta0[i, 1] - 30.0, eta0[i, 0] - 30.0)
        angle = (math.atan2(eta[i, 1] - 30.0, eta[i, 0] - 30.0) - start - turned + math.pi) % (2 * math.pi) - math.pi
        assert abs(angle) < 1e-6


@pytest.mark.parametrize("kernels", KERNEL_MODES, ids=lambda k: "compiled" if k else "numpy")
def test_a_drifting_vessel_follows_the_time_varying_double_gyre(kernels):
    field = DoubleGyre(amplitude=0.2, epsilon=0.25, period=100.0, region=REGION)
    model = core.StepModel(_scenario(field), use_kernels=kernels)
    eta0 = np.array([[10.0, 20.0, 0.0], [33.0, 41.0, 1.0], [55.0, 5.0, -2.0]])
    eta, _ = _run(model, eta0, np.zeros((3, 3)), np.zeros((3, 2)), periods=150, t0=7.0)
    for i in range(3):
        expected, _ = _reference(_gyre_w, eta0[i], np.zeros(3), (0.0, 0.0), 150.0, t0=7.0)
        assert np.hypot(*(eta[i, :2] - expected[:2])) <= 1e-6 * 30.0
        assert eta[i, 2] == eta0[i, 2]


@pytest.mark.parametrize("kernels", KERNEL_MODES, ids=lambda k: "compiled" if k else "numpy")
def test_a_thrusting_vessel_in_the_gyre_against_the_reference(kernels):
    """Thrust held over the period, a moving start: the whole coupled ODE (RK4 at 1/16 s)."""
    field = DoubleGyre(amplitude=0.2, epsilon=0.25, period=100.0, region=REGION)
    model = core.StepModel(_scenario(field, physics_substeps=16), use_kernels=kernels)
    eta0 = np.array([[20.0, 30.0, 0.4]])
    nu0 = np.array([[0.3, -0.05, 0.02]])
    action = np.array([[0.6, -0.3]])
    eta, nu = _run(model, eta0, nu0, action, periods=40, t0=3.0)
    tau = action[0] * [CYBERSHIP2.thrust_max, CYBERSHIP2.torque_max]
    expected_eta, expected_nu = _reference(_gyre_w, eta0[0], nu0[0], tau, 40.0, t0=3.0)
    travelled = math.hypot(*(expected_eta[:2] - eta0[0, :2]))
    assert np.hypot(*(eta[0, :2] - expected_eta[:2])) <= 1e-6 * travelled
    heading = (eta[0, 2] - expected_eta[2] + math.pi) % (2 * math.pi) - math.pi
    assert abs(heading) < 1e-6
    np.testing.assert_allclose(nu[0], expected_nu, atol=1e-7)


@dataclasses.dataclass(frozen=True)
class _AsSpatial(CurrentField):
    """A uniform current that reports itself spatial: it goes the spatial way (numpy, at the vessels)."""

    inner: CurrentField

    is_uniform = False

    def uniform_velocity(self, state, t):
        raise NotImplementedError("spatial")

    def displacement(self, state, t, durations):
        raise NotImplementedError("spatial")

    def velocity(self, state, points, t):
        return self.inner.velocity(state, points, t)

    def max_speed(self, horizon):
        return self.inner.max_speed(horizon)


@pytest.mark.parametrize("mode", ["thrust", "velocity"])
@pytest.mark.parametrize(
    "current", [ConstantCurrent((0.2, -0.1)), RotaryTidalCurrent((0.1, 0.05), 0.2, 40.0, 0.3)], ids=["steady", "tide"]
)
def test_a_uniform_current_integrates_the_same_either_way(current, mode):
    """The uniform path (compiled, tabulated at the stage times) against the same current taken as a field."""
    rng = np.random.default_rng(7)
    batch, n = 3, 8
    eta0 = np.concatenate([rng.uniform(0, 60, (batch, n, 2)), rng.uniform(-3, 3, (batch, n, 1))], -1)
    nu0 = rng.normal(0, 0.3, (batch, n, 3))
    action = rng.uniform(-1, 1, (batch, n, 2))
    coefficients = np.broadcast_to(CYBERSHIP2.coefficients, (batch, n, 6)).copy()
    results = []
    for wrapped, kernels in [(False, True), (False, False), (True, True)]:
        model = core.StepModel(_scenario(_AsSpatial(current) if wrapped else current, action_mode=mode), kernels)
        eta, nu, t = eta0, nu0, np.array([0.0, 5.0, 12.0])
        for _ in range(10):
            eta, nu, tau_mean, _ = core.integrate(model, eta, nu, coefficients, action, np.zeros((batch, 0)), t)
            t = t + 1.0
        results.append((eta, nu, tau_mean))
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.skipif(not HAVE_NUMBA, reason="compares the compiled field kernel with the numpy reference")
@pytest.mark.parametrize("mode", ["thrust", "velocity"])
@pytest.mark.parametrize("name", list(FIELDS) + list(ISLANDS))
def test_compiled_fields_agree_with_the_numpy_reference(name, mode):
    rng = np.random.default_rng(8)
    batch, n = 3, 5
    eta0 = np.concatenate([rng.uniform(-30, 90, (batch, n, 2)), rng.uniform(-3, 3, (batch, n, 1))], -1)
    nu0 = rng.normal(0, 0.3, (batch, n, 3))
    action = rng.uniform(-1, 1, (batch, n, 2))
    coefficients = np.broadcast_to(CYBERSHIP2.coefficients, (batch, n, 6)).copy()
    results = []
    for kernels, parallel in [(True, False), (True, True), (False, False)]:
        model = core.StepModel(_scenario({**FIELDS, **ISLANDS}[name], action_mode=mode), use_kernels=kernels)
        assert (model.field_kernel is not None) == kernels
        eta, nu, t = eta0, nu0, np.array([0.0, 33.0, 61.5])
        for _ in range(12):
            eta, nu, tau_mean, _ = core.integrate(
                model, eta, nu, coefficients, action, np.zeros((batch, 0)), t, parallel=parallel
            )
            t = t + 1.0
        results.append((eta, nu, tau_mean))
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-11)


# ------------------------------------------------------------------------------------------ what the vessels see


@pytest.mark.parametrize("kernels", KERNEL_MODES, ids=lambda k: "compiled" if k else "numpy")
def test_vessels_observe_the_current_where_they_are(kernels):
    field = FIELDS["vortex"]
    model = core.StepModel(_scenario(field), use_kernels=kernels)
    rng = np.random.default_rng(9)
    batch, n, m = 2, model.n_vessels, model.config.density.n_kernels
    eta = np.concatenate([rng.uniform(0, 60, (batch, n, 2)), rng.uniform(-3, 3, (batch, n, 1))], -1)
    nu, t, state = np.zeros((batch, n, 3)), np.array([3.0, 50.0]), np.zeros((batch, 0))
    centres, weights = rng.uniform(0, 60, (batch, m, 2)), np.ones((batch, m))
    scales = core.observation_scales(model, 1.0)
    at_vessels = field.velocity(state, eta[..., :2], t)
    np.testing.assert_array_equal(core.current_at_vessels(model, state, eta[..., :2], t), at_vessels)
    obs = core.observe(model, scales, eta, nu, state, t, centres, weights, np.zeros(batch), None)
    seen = model.observation_layout.unpack(obs, scales)["current"]
    np.testing.assert_allclose(seen, at_vessels, rtol=1e-6, atol=1e-7)  # float32
    assert np.ptp(seen[..., 0]) > 0.01, "the vessels see different currents"
    # the global state carries the current at Q's centre
    global_state = core.global_state(model, scales, eta, nu, state, t, centres, weights, np.zeros(batch))
    centre = np.broadcast_to([30.0, 30.0], (batch, 1, 2))
    expected = field.velocity(state, centre, t)[:, 0]
    np.testing.assert_allclose(model.state_layout.unpack(global_state, scales)["current"], expected, atol=1e-7)


def test_the_warped_partition_refuses_a_spatial_current():
    config = _scenario(FIELDS["gyre"])
    object.__setattr__(config, "metric", MetricConfig(kind="warped"))
    with pytest.raises(
        FieldValueError, match=r"metric\.kind 'warped'.*DoubleGyre varies over Q: use metric kind 'reach'"
    ):
        core.StepModel(config)
