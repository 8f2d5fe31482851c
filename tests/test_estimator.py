"""The estimator (quadsim.sensing.estimator) against closed forms, driven by measurements made here.

Each test builds the estimator's buffer with :class:`EstimatorLayout`, feeds
:func:`quadsim.sensing.estimator.estimate` noise-free measurements of a motion whose answer is known, and
compares. Closed forms (small-angle where said; derived in docs/sensing.md):

* static vehicle, gyro bias b, k_I > 0: the bias estimate converges to b (all three axes, the
  yaw one through the heading sensor) and the attitude error to 0;
* static, k_I = 0: the accelerometer correction balances the bias, b + k_P (v x v_hat) = 0, so
  R_hat^T e3 = (-sin theta, sin phi cos theta, .) has sin theta = b_y / k_P and
  sin phi cos theta = b_x / k_P exactly;
* static, accelerometer bias b_x along body x: the tilt estimate aligns gravity with the biased
  specific force, theta_hat = atan2(b_x, g) (tilt and horizontal bias are inseparable at rest);
  along body z it is the position filter's down-axis bias state that converges to b_z;
* constant NED velocity v, position samples with latency L steps: with latency compensation the
  estimate converges to the truth (zero lag); without, to p - v L dt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsim.sensing import estimator
from quadsim.sensing.estimator import AxisFilter, EstimatorGains, EstimatorLayout, kalman_gain, transition

DT = 1e-3
G = 9.81
G_NED = np.array([0.0, 0.0, G])


def layout(gains: EstimatorGains, divisor=10, latency=0, heading=(10, 0), noise=0.01, velocity_noise=None):
    axes = tuple(AxisFilter(divisor, latency, 0, noise, velocity_noise) for _ in range(3))
    return EstimatorLayout(DT, axes, gains, heading, accel_noise_density=4e-3)


def x_state(p=(0.0, 0.0, -2.0), v=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0)):
    """Paper-frame state with body velocity = NED velocity (the tests' attitudes are level, psi 0)."""
    x = np.zeros(12)
    x[0:3], x[6:9], x[9:12] = v, p, euler
    return x


def fly(lay: EstimatorLayout, x0, n, imu, truth_pos=lambda k: None, heading=0.0, pos_divisor=10, pos_latency=0,
        head_divisor=10):
    """Run n steps: imu(k) -> (6,) FRD sample; truth_pos(k) -> NED position (3,) (or None: the
    initial one); samples taken every divisor steps arrive pos_latency steps later. Returns the
    estimates (n, 12) and the buffer."""
    e = np.zeros(lay.size)
    lay.write(e, x0, G_NED)
    out = np.zeros((n, 12))
    pos, head, baro = np.zeros(6), np.array([heading]), np.zeros(1)
    for k in range(n):
        j = k - pos_latency
        new_pos = j >= 0 and j % pos_divisor == 0
        if new_pos:
            p = truth_pos(j)
            pos[0:3] = x0[6:9] if p is None else p
        new_head = k % head_divisor == 0
        out[k] = estimator.estimate(k, imu(k), pos, head, baro, new_pos, new_head, False, e)
    return out, e


def level_imu(gyro=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0)):
    sample = np.array([*gyro, accel_bias[0], accel_bias[1], -G + accel_bias[2]])
    return lambda k: sample


def test_static_vehicle_with_a_biased_gyro_learns_the_bias():
    bias = np.array([0.02, -0.015, 0.01])
    lay = layout(EstimatorGains(attitude_gain=2.0, gyro_bias_gain=1.0, heading_gain=2.0, heading_bias_gain=1.0))
    x0 = x_state()
    out, e = fly(lay, x0, 40_000, level_imu(gyro=bias))
    # (s + 1)^2 for tilt (k_P = 2, k_I = 1): after 40 s the error is ~40^2 e^-40 of the initial.
    np.testing.assert_allclose(EstimatorLayout.gyro_bias(e), bias, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out[-1, 9:12], 0.0, atol=1e-9)  # the attitude error is gone
    np.testing.assert_allclose(out[-1, 3:6], 0.0, atol=1e-9)  # the rates the controller sees are unbiased
    # And it did have to learn: half a second in, the tilt had drifted.
    assert np.max(np.abs(out[500, 9:11])) > 1e-3


def test_static_vehicle_without_bias_adaptation_settles_at_b_over_kp():
    kp = 1.0
    bias = np.array([0.02, -0.01, 0.0])
    lay = layout(EstimatorGains(attitude_gain=kp, gyro_bias_gain=0.0), heading=None)
    out, _ = fly(lay, x_state(), 40_000, level_imu(gyro=bias))  # e^-40 of the start is left
    theta = math.asin(bias[1] / kp)
    phi = math.asin(bias[0] / (kp * math.cos(theta)))
    np.testing.assert_allclose(out[-1, 9:11], [phi, theta], rtol=1e-9, atol=1e-12)


def test_accelerometer_bias_tilts_the_estimate_or_is_learnt_by_the_position_filter():
    bx, bz = 0.05, -0.08
    # accel_bias_noise 2 puts the filter's bias pole at -4 rad/s (-q_b^1/2 / q_a^1/2 of the model).
    lay = layout(EstimatorGains(attitude_gain=2.0, gyro_bias_gain=0.0, accel_bias_noise=2.0), heading=None)
    out, e = fly(lay, x_state(), 30_000, level_imu(accel_bias=(bx, 0.0, bz)))
    # The specific force is (bx, 0, -g + bz): the tilt estimate makes it point along gravity.
    np.testing.assert_allclose(out[-1, 10], math.atan2(bx, G - bz), rtol=1e-9)
    np.testing.assert_allclose(out[-1, 9], 0.0, atol=1e-12)
    # Rotated to NED it is vertical, of magnitude sqrt(bx^2 + (g - bz)^2): what exceeds g is the
    # down axis' bias (NED down = -up), learnt by the position filter; position holds.
    excess = G - math.hypot(bx, G - bz)
    np.testing.assert_allclose(EstimatorLayout.accel_bias(e), [0.0, 0.0, excess], atol=1e-9)
    np.testing.assert_allclose(out[-1, 6:9], [0.0, 0.0, -2.0], atol=1e-9)


def test_yaw_is_held_by_the_heading_sensor_against_a_yaw_rate_bias():
    bias = np.array([0.0, 0.0, 0.03])
    lay = layout(EstimatorGains(heading_gain=2.0, heading_bias_gain=1.0))
    out, e = fly(lay, x_state(), 40_000, level_imu(gyro=bias))
    assert EstimatorLayout.gyro_bias(e)[2] == pytest.approx(bias[2], abs=1e-9)
    assert abs(out[-1, 11]) < 1e-9
    # Without the heading sensor the yaw drifts by the bias, untouched by the accelerometer.
    lay = layout(EstimatorGains(), heading=None)
    out, _ = fly(lay, x_state(), 2_000, level_imu(gyro=bias))
    assert out[-1, 11] == pytest.approx(bias[2] * 1999 * DT, rel=1e-9)


@pytest.mark.parametrize("compensate", [True, False])
def test_constant_velocity_lag_is_zero_with_latency_compensation_and_v_L_dt_without(compensate):
    v = np.array([1.5, -0.8, 0.4])  # NED [m/s]
    n_div, lat = 10, 25  # 100 Hz samples arriving 25 ms late: more than two sample periods
    p0 = np.array([0.0, 0.0, -2.0])
    lay = layout(EstimatorGains(compensate_latency=compensate, accel_bias_noise=2.0), divisor=n_div, latency=lat,
                 noise=0.01)
    x0 = x_state(p=p0)  # the estimator starts at rest: the vehicle already moves at v
    out, _ = fly(lay, x0, 20_000, level_imu(), truth_pos=lambda j: p0 + v * j * DT,
                 pos_divisor=n_div, pos_latency=lat)
    k = np.arange(len(out))
    truth = p0 + np.outer(k * DT, v)
    lag = out[:, 6:9] - truth
    expected = np.zeros(3) if compensate else -v * lat * DT
    np.testing.assert_allclose(lag[-2000:], np.tile(expected, (2000, 1)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(out[-1, 0:3], v, atol=1e-9)  # the velocity estimate is exact
    assert np.max(np.abs(lag[:200] - expected)) > 1e-3  # it started wrong and converged


def test_kalman_gain_is_the_fixed_point_of_the_riccati_recursion():
    axis = AxisFilter(divisor=20, latency=0, source=0, position_noise=0.5, velocity_noise=0.1)
    q_a, q_b = 0.25, 0.01
    K = kalman_gain(axis, DT, q_a, q_b)
    phi = transition(20, DT)
    Q = estimator.process_noise(20 * DT, q_a, q_b)
    H = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    R = np.diag([0.25, 0.01])
    P = np.eye(3)
    for _ in range(5000):  # iterate the Kalman filter's covariance to its steady state
        S = H @ P @ H.T + R
        Kk = P @ H.T @ np.linalg.inv(S)
        P = phi @ (np.eye(3) - Kk @ H) @ P @ phi.T + Q
    np.testing.assert_allclose(K, Kk, rtol=1e-8)
    # Error dynamics of the sampled filter are stable.
    assert np.max(np.abs(np.linalg.eigvals((np.eye(3) - K @ H) @ phi))) < 1.0
