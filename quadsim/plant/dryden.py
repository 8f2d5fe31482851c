"""Dryden turbulence (MIL-F-8785C, low altitude): spectra, shaping filters and their exact
discretisation.

Frames and units: the three components are the turbulence velocity along the mean wind (u,
horizontal), across it (v, horizontal, to the right of u looking downwind) and down (w) [m/s];
:mod:`quadsim.plant.air` rotates them into NED. Frequencies: omega [rad/s] temporal, f [Hz].

**Low-altitude model** (MIL-F-8785C, h < 1000 ft; h in feet in the formulas)::

    L_w = h,        L_u = L_v = h / (0.177 + 0.000823 h)^1.2                 scale lengths [ft]
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 intensities

W20 is the mean wind speed at 20 ft (6.1 m); the specification's light, moderate and severe
turbulence are W20 = 15, 30 and 45 knots (:data:`INTENSITY`). The model is specified for
10 ft <= h <= 1000 ft; :func:`low_altitude` refuses altitudes outside.

**Spectra and shaping filters.** Taylor's frozen-turbulence hypothesis turns the spatial spectra
into temporal ones at the speed V [m/s] with which the air is convected past the vehicle
(its airspeed; for a hovering vehicle, the mean wind speed). With tau = L / V::

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (tau_u omega)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (tau_v omega)^2) / (1 + (tau_v omega)^2)^2    (w alike)

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + tau_u s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) tau_v s) / (1 + tau_v s)^2                 (w alike)

Phi is one-sided in omega: sigma^2 = integral_0^inf Phi d omega, and Phi = |H(j omega)|^2, so H is
driven by white noise of intensity pi (autocorrelation pi delta(t)). The one-sided PSD per Hz,
what :func:`scipy.signal.welch` estimates, is S(f) = 2 pi Phi(2 pi f) (:func:`psd`).

**Exact discretisation** (:class:`DiscreteDryden`). Each filter is a linear SDE
dx = A x dt + B dW with E[dW^2] = pi dt, output y = C x (strictly proper: no feed-through). Over a
sample period h its exact transition is x_{k+1} = e^{A h} x_k + w_k with w_k ~ N(0, Q_d),
Q_d = integral_0^h e^{A s} B pi B^T e^{A^T s} ds (Van Loan's matrix exponential), and the
stationary state covariance P solves A P + P A^T + pi B B^T = 0. Started from x_0 ~ N(0, P), the
samples y_k = C x_k have exactly the autocovariance of the continuous process at the sample
times: the discretisation is exact in distribution, not an approximation of a given order. Their
spectrum is the continuous one folded at the Nyquist frequency (:meth:`DiscreteDryden.psd`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit

from quadsim.errors import ConfigError

FT = 0.3048  #: [m] per foot
KNOT = 0.514444  #: [m/s] per knot
#: W20 [m/s] of the specification's named intensities (15, 30, 45 knots).
INTENSITY = {"light": 15 * KNOT, "moderate": 30 * KNOT, "severe": 45 * KNOT}
#: [m] the low-altitude model's range of altitudes, 10-1000 ft.
ALTITUDE_RANGE = (10 * FT, 1000 * FT)
#: Intensity of the continuous white noise driving the filters (Phi one-sided in omega).
NOISE_INTENSITY = math.pi
#: Filter states per axis (u: first order; v, w: second order) and in total.
STATES = (1, 2, 2)
N_STATES = sum(STATES)


@dataclass(frozen=True)
class DrydenParameters:
    """The low-altitude model at one altitude and convection speed.

    Attributes:
        sigma: (3,) intensities sigma_u, sigma_v, sigma_w [m/s].
        length: (3,) scale lengths L_u, L_v, L_w [m].
        speed: convection speed V [m/s] (> 0).
    """

    sigma: tuple[float, float, float]
    length: tuple[float, float, float]
    speed: float

    @property
    def tau(self) -> np.ndarray:
        """(3,) time constants L / V [s]."""
        return np.asarray(self.length) / self.speed


def low_altitude(w20: float, altitude: float, speed: float) -> DrydenParameters:
    """MIL-F-8785C low-altitude intensities and scale lengths.

    Args:
        w20: mean wind speed at 20 ft [m/s] (> 0), the turbulence level (:data:`INTENSITY`).
        altitude: height above ground [m], within :data:`ALTITUDE_RANGE`.
        speed: convection speed V [m/s] (> 0).
    """
    for name, value in (("w20", w20), ("altitude", altitude), ("speed", speed)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"Dryden {name} must be a finite number > 0, got {value!r}")
    lo, hi = ALTITUDE_RANGE
    if not lo <= altitude <= hi:
        raise ConfigError(f"Dryden altitude {altitude:g} m is outside the low-altitude model's "
                          f"{lo:.3f}-{hi:.1f} m (10-1000 ft)")
    h_ft = altitude / FT
    d = 0.177 + 0.000823 * h_ft
    l_uv = h_ft / d**1.2 * FT
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / d**0.4
    return DrydenParameters((sigma_uv, sigma_uv, sigma_w), (l_uv, l_uv, altitude), float(speed))


def psd(params: DrydenParameters, f: np.ndarray) -> np.ndarray:
    """The closed-form one-sided PSDs S(f) = 2 pi Phi(2 pi f) of u, v, w, (3, n) [(m/s)^2/Hz], at
    the frequencies f (n,) [Hz]."""
    omega = 2 * np.pi * np.asarray(f, dtype=float)
    out = np.empty((3, omega.size))
    V = params.speed
    for i, (s, L) in enumerate(zip(params.sigma, params.length)):
        a = (L * omega / V) ** 2
        if i == 0:
            phi = s * s * 2 * L / (np.pi * V) / (1 + a)
        else:
            phi = s * s * L / (np.pi * V) * (1 + 3 * a) / (1 + a) ** 2
        out[i] = 2 * np.pi * phi
    return out


def state_space(params: DrydenParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three shaping filters as one block-diagonal system (A (5, 5), B (5, 3), C (3, 5)):
    u first order, v and w in controllable canonical form,
    (K / tau^2) (1 + sqrt(3) tau s) / (s^2 + (2 / tau) s + 1 / tau^2)."""
    a = np.zeros((N_STATES, N_STATES))
    b = np.zeros((N_STATES, 3))
    c = np.zeros((3, N_STATES))
    V = params.speed
    i = 0
    for axis, (s, L, n) in enumerate(zip(params.sigma, params.length, STATES)):
        tau = L / V
        if n == 1:
            k = s * math.sqrt(2 * L / (math.pi * V))
            a[i, i] = -1 / tau
            b[i, axis] = 1.0
            c[axis, i] = k / tau
        else:
            k = s * math.sqrt(L / (math.pi * V))
            a[i, i + 1] = 1.0
            a[i + 1, i] = -1 / tau**2
            a[i + 1, i + 1] = -2 / tau
            b[i + 1, axis] = 1.0
            c[axis, i] = k / tau**2
            c[axis, i + 1] = k * math.sqrt(3) / tau
        i += n
    return a, b, c


@dataclass(frozen=True)
class DiscreteDryden:
    """The exact sampled-data form of the filters at sample period h (see the module docstring).

    Attributes:
        params: the continuous model.
        h: sample period [s].
        phi: (5, 5) e^{A h}.
        noise: (5, 5) lower Cholesky factor of Q_d (w_k = noise @ eps_k, eps_k ~ N(0, I)).
        stationary: (5, 5) lower Cholesky factor of the stationary covariance P.
        c: (3, 5) output matrix.
    """

    params: DrydenParameters
    h: float
    phi: np.ndarray
    noise: np.ndarray
    stationary: np.ndarray
    c: np.ndarray

    @classmethod
    def of(cls, params: DrydenParameters, h: float) -> DiscreteDryden:
        if not (math.isfinite(h) and h > 0):
            raise ConfigError(f"Dryden sample period must be > 0 s, got {h!r}")
        a, b, c = state_space(params)
        g = NOISE_INTENSITY * b @ b.T
        n = N_STATES
        # Van Loan: expm([[-A, G], [0, A^T]] h) = [[., Phi^-1 Q_d], [0, Phi^T]].
        m = np.zeros((2 * n, 2 * n))
        m[:n, :n], m[:n, n:], m[n:, n:] = -a, g, a.T
        e = scipy.linalg.expm(m * h)
        phi = e[n:, n:].T
        qd = phi @ e[:n, n:]
        qd = 0.5 * (qd + qd.T)
        p = scipy.linalg.solve_continuous_lyapunov(a, -g)
        p = 0.5 * (p + p.T)
        return cls(params, float(h), phi, _cholesky(qd), _cholesky(p), c)

    def variance(self) -> np.ndarray:
        """(3,) stationary output variances C P C^T (= sigma^2 of each axis)."""
        p = self.stationary @ self.stationary.T
        return np.einsum("ij,jk,ik->i", self.c, p, self.c)

    def psd(self, f: np.ndarray) -> np.ndarray:
        """One-sided PSD (3, n) [(m/s)^2/Hz] of the *sampled* process at f (n,) [Hz], 0 <= f <= 1/(2h):
        S(f) = 2 h G Q_d G^H with G = C (z I - Phi)^-1, z = e^{j 2 pi f h} (the aliased continuous
        spectrum, exactly)."""
        qd = self.noise @ self.noise.T
        out = np.empty((3, np.size(f)))
        eye = np.eye(N_STATES)
        for j, fj in enumerate(np.atleast_1d(f)):
            z = np.exp(2j * np.pi * fj * self.h)
            g = self.c @ np.linalg.inv(z * eye - self.phi)
            out[:, j] = 2 * self.h * np.real(np.einsum("ij,jk,ik->i", g, qd, g.conj()))
        return out

    def generate(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n samples (n, 3) [m/s] of a stationary realisation (state drawn from P, then n - 1
        transitions), from ``rng`` only."""
        state = self.stationary @ rng.standard_normal(N_STATES)
        eps = rng.standard_normal((n, N_STATES))
        out = np.empty((n, 3))
        propagate(self.phi, self.noise, self.c, state, eps, out)
        return out


def _cholesky(m: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive semi-definite matrix (eigen-decomposition
    fallback for a numerically singular one)."""
    try:
        return np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(m)
        return v * np.sqrt(np.maximum(w, 0.0))


@njit(cache=True, nogil=True)
def propagate(phi, noise, c, state, eps, out):
    """Run the sampled filters over len(out) steps: out[k] = C x_k, then
    x_{k+1} = Phi x_k + noise eps[k]. ``state`` (5,) holds x_0 on entry and x_n on return."""
    n = state.shape[0]
    tmp = np.empty(n)
    for k in range(out.shape[0]):
        for i in range(c.shape[0]):
            acc = 0.0
            for j in range(n):
                acc += c[i, j] * state[j]
            out[k, i] = acc
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += phi[i, j] * state[j] + noise[i, j] * eps[k, j]
            tmp[i] = acc
        for i in range(n):
            state[i] = tmp[i]
