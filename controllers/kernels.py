"""Compiled per-step maths of the built-in controllers: the one implementation of their equations.

A control step of the adaptive controllers is a few hundred multiply-adds over 4-, 8- and 12-vectors
per model. In numpy every one of those is a separate call (~1 us of overhead each: ~250 us a step
for mm-l1); written here as plain loops and compiled by numba, the step costs well under a
microsecond per model. :class:`~quadsim.controllers.predictor.PredictorBank`,
:class:`~quadsim.controllers.adaptive.AdaptiveController` and :class:`~quadsim.controllers.lqr.LQR` own the arrays
and call these kernels; the simulator's compiled loop (:mod:`quadsim.loop.rollout`) calls the same kernels.

Equations (numbers as in the paper, Souanef et al. 2023):

* :func:`lqr_command` — the baseline u = u_eq + K_l x + K_g r (Eq. 10 with u = K_g r);
* :func:`prediction_error`, :func:`adapt`, :func:`predict` — the prediction error, the adaptation
  laws Eq. (15)/(24) with the projection operator (:func:`bounded_update`) and the state predictor
  Eq. (14)/(23), for M models at once;
* :func:`switch` — the switching costs and rule, Eq. (27);
* :func:`adaptive_command` — one step of the adaptive controllers: the above, then the L1 law
  Eqs. (16)-(17)/(25)-(26) or certainty equivalence, the command u_cmd = beta_a (u_eq + K_l x + u_a)
  and every model's applied input v_i (:mod:`quadsim.controllers.adaptive` says it in words).

Argument packing. Numba unboxes every array argument of a call from Python (~80 ns each), and a
controller has 25 arrays: ~2 us a step for that alone. So each owner keeps its arrays back to back
in one float64 buffer (:class:`PackedArrays`); its public attributes (``bank.xhat``, ...) are numpy
views into that buffer. An entry point (``bank_*``, ``adaptive_*``, ``lqr_command``) gets the buffer
alone, rebuilds the same views (:func:`bank_views`, :func:`controller_views`) and calls the maths
with named arrays. Write into those attributes (``bank.xhat[i] = x``); never rebind them.

Products by the constant matrices of the predictor and the adaptation (``zoh``, ``gradient``) read
their transposed copies (``zoh_t``, ``gradient_t``, exact copies filled at design time), so the 12
row sums of a product run side by side in vector lanes (:func:`hold_lanes`,
:func:`gradient_lanes`; the copies padded to 16 columns with zeros). Each sum still starts at 0.0
and adds its terms in the order k = 0, 1, ..., so the bits are those of the plain row-by-row loop.

Vectorising without fastmath. numba runs LLVM's loop vectoriser but not its SLP (straight-line)
vectoriser, and LLVM fully unrolls short constant loops before the loop vectoriser sees them, so
hand-unrolled or 12-long loops stay scalar. The kernels that vectorise are written as loops LLVM
keeps: the projected updates as one branch-free loop per estimate field (:func:`project`; theta's,
stored column by column, with theta_i x in the same pass, :func:`project_theta`), the
predictor's rows as a 16-lane loop around its sums (:func:`hold_lanes`). Vector lanes do the same
IEEE operations in the same order as the scalar code, so the results are the same to the bit; only
a NaN's sign or payload, which follows the order the compiler puts an operation's operands in, may
differ (no result depends on it: a non-finite state ends a flight).

Compilation: ``cache=True`` keeps the machine code under ``__pycache__``; the first call in a fresh
checkout compiles (see the README for how long), later processes load it. A cached kernel calls
only kernels of its own file: numba checks the source file of the cached function alone, so a
cached call across files would keep stale machine code after the callee's file changed
(:mod:`quadsim.loop.rollout` explains how its loop handles that).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.lib.stride_tricks import as_strided

#: Boundary layer of the projection operator, as a fraction of the half-range: the default ``eps``
#: of :func:`quadsim.controllers.projection.proj` (a test checks they agree).
PROJECTION_EPS = 0.1

JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


class PackedArrays:
    """Named float64 arrays stored back to back in one buffer that starts with its own index.

    ``buf[i]`` and ``buf[i + 1]`` (as integers) are where field i starts and ends in ``buf``, for
    i < len(fields); the fields follow that index. A kernel gets just ``buf`` and rebuilds any
    field as a view by its index (:func:`field_vec`, :func:`field_mat`, :func:`field_cube`).

    Args:
        fields: name -> shape, in the order of the kernel's field indices.

    Attributes:
        buf: (size,) the buffer.
        views: name -> numpy view of its field, with its shape (a user of the buffer may replace
            a view by a strided one over the same field: the predictor bank's theta is (M, 4, 12)
            over its column-by-column (12, W) field, and omega, sigma and drive are (M, 4)
            slices of their padded (M, W/M)-wide rows; see ``bank_arrays``).
    """

    def __init__(self, fields: dict[str, tuple[int, ...]]):
        sizes = [int(np.prod(shape, dtype=np.int64)) for shape in fields.values()]
        off = len(fields) + 1 + np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.buf = np.zeros(int(off[-1]))
        self.buf[: len(off)] = off  # exact: the offsets are far below 2**53
        self.views = {name: self.buf[off[i] : off[i + 1]].reshape(shape)
                      for i, (name, shape) in enumerate(fields.items())}


# Views by field index. as_strided rather than reshape: numba's reshape calls a runtime helper
# (~15 ns, ~0.4 us a step over all fields), as_strided is ~1 ns; the shapes come from the index.


@njit(inline="always", **JIT)
def field_vec(buf, i):
    return buf[int(buf[i]) : int(buf[i + 1])]


@njit(inline="always", **JIT)
def field_mat(buf, i, cols):
    a, b = int(buf[i]), int(buf[i + 1])
    return as_strided(buf[a:b], shape=((b - a) // cols, cols), strides=(8 * cols, 8))


@njit(inline="always", **JIT)
def field_rows(buf, i, rows):
    """Field i as a (rows, size // rows) matrix (for a field whose width varies)."""
    a, b = int(buf[i]), int(buf[i + 1])
    cols = (b - a) // rows
    return as_strided(buf[a:b], shape=(rows, cols), strides=(8 * cols, 8))


@njit(inline="always", **JIT)
def field_cube(buf, i, rows, cols):
    a, b = int(buf[i]), int(buf[i + 1])
    shape = ((b - a) // (rows * cols), rows, cols)
    return as_strided(buf[a:b], shape=shape, strides=(8 * rows * cols, 8 * cols, 8))


@njit(inline="always", **JIT)
def clip(value, lo, hi):
    """np.clip for one number (NaN passes through)."""
    if value < lo:
        return lo
    if value > hi:
        return hi
    return value


# --------------------------------------------------------------------------------------------
# Projection operator (quadsim.controllers.projection, scalar form)
# --------------------------------------------------------------------------------------------


@njit(inline="always", **JIT)
def bounded_update(theta, rate, dt, lo, hi, eps):
    """``clip(theta + dt * Proj(theta, rate), lo, hi)`` for one estimate in the box [lo, hi].

    Proj as in :func:`quadsim.controllers.projection.proj`: with c = (lo+hi)/2, h = (hi-lo)/2 and
    f = ((theta-c)^2/h^2 - (1-eps)^2) / (1 - (1-eps)^2), the rate is scaled by 1 - min(f, 1)
    when f > 0 and it points outward; the clip catches a single step's overshoot.
    """
    c = 0.5 * (hi + lo)
    d = theta - c
    h = 0.5 * (hi - lo)
    inner = (1.0 - eps) * (1.0 - eps)
    # Outward (Proj may scale the rate down) and near the boundary: f > 0 exactly when
    # d^2/h^2 > inner, so the divisions are skipped when clearly inside the inner box. One
    # branch, rarely taken: a branch on the sign of rate * d alone goes either way at random
    # (mispredicted about half the time, ~10 % of an adaptive step).
    if (rate * d > 0.0) & (d * d > 0.999 * inner * (h * h)):
        f = (d * d / (h * h) - inner) / (1.0 - inner)
        if f > 0.0:
            rate = rate * (1.0 - min(f, 1.0))
    return clip(theta + dt * rate, lo, hi)


@njit(inline="always", **JIT)
def projection_box(lo, hi, eps):
    """The constants of :func:`bounded_update` for the box [lo, hi], computed by the same
    expressions: c, h^2, the near-boundary threshold 0.999 (1-eps)^2 h^2, (1-eps)^2 and
    1 - (1-eps)^2 (so they round as there)."""
    c = 0.5 * (hi + lo)
    h = 0.5 * (hi - lo)
    inner = (1.0 - eps) * (1.0 - eps)
    hh = h * h
    return c, hh, 0.999 * inner * hh, inner, 1.0 - inner


@njit(inline="always", **JIT)
def bounded_select(theta, rate, dt, lo, hi, c, hh, thr, inner, omi):
    """:func:`bounded_update` without branches, bit for bit (the constants from
    :func:`projection_box`): every candidate is computed and the one the branches would take is
    selected (``a if cond else b`` of values already computed compiles to a select), so a loop of
    these vectorises. f is computed even where it is not used; with NaN or inf the conditions are
    false exactly where the branches' are, and min(f, 1) is only used where f > 0."""
    d = theta - c
    dd = d * d
    f = (dd / hh - inner) / omi
    take = (rate * d > 0.0) & (dd > thr) & (f > 0.0)
    f1 = 1.0 if 1.0 < f else f  # min(f, 1.0) as Python's min (the first unless the second is smaller)
    scaled = rate * (1.0 - f1)
    r = scaled if take else rate
    v = theta + dt * r
    w = hi if v > hi else v
    return lo if v < lo else w  # clip: NaN passes through


@njit(inline="always", **JIT)
def project(est, rate, dt, lo, hi, eps):
    """``est[p] = bounded_update(est[p], rate[p], dt, lo, hi, eps)`` for every p of the flat
    arrays ``est`` and ``rate``, as one branch-free loop (:func:`bounded_select`) that LLVM
    vectorises (8 estimates at a time with AVX-512, 4 with AVX2) without fastmath: the same bits."""
    c, hh, thr, inner, omi = projection_box(lo, hi, eps)
    for p in range(est.shape[0]):
        est[p] = bounded_select(est[p], rate[p], dt, lo, hi, c, hh, thr, inner, omi)


# --------------------------------------------------------------------------------------------
# Baseline LQR
# --------------------------------------------------------------------------------------------

#: Fields of the LQR's packed buffer: gains, limits (rows u_eq, u_min, u_max), the command.
LQR_FIELDS = ("k_l", "k_g", "limits", "cmd")
L_KL, L_KG, L_LIMITS, L_CMD = range(len(LQR_FIELDS))
#: Rows of a ``limits`` field.
U_EQ, U_MIN, U_MAX = range(3)


def lqr_shapes() -> dict[str, tuple[int, ...]]:
    return dict(zip(LQR_FIELDS, [(4, 12), (4, 4), (3, 4), (4,)]))


@njit(inline="always", **JIT)
def reference_yaw(x, r):
    """The reference yaw r[3] [rad] as K_g r uses it. A reference row of 4 (the paper's r): as
    given. A longer row (a controller with a feed-forward, or a reference whose yaw leaves
    (-pi, pi], quadsim.controllers.feedforward): shifted by the whole turns that bring it within
    pi of the measured yaw x[11] (which is wrapped to (-pi, pi]), so the yaw error is taken on
    the nearest branch and a heading that turns for ever is tracked. K_g's yaw column is
    -K_l's, so only the error psi - psi_r enters the command."""
    if r.shape[0] <= 4:
        return r[3]
    turn = 2.0 * math.pi
    return r[3] + turn * math.floor((x[11] - r[3]) / turn + 0.5)


@njit(**JIT)
def lqr_command(x, r, lq):
    """Eq. (10) with u = K_g r: ``cmd = clip(u_eq + K_l x + K_g r, u_min, u_max)`` from the LQR's
    buffer ``lq``; returns the ``cmd`` field (4,) [V^2]. A reference row r longer than 4 carries
    a feed-forward u_ff (4,) after [X Y Z psi], added to K_g r."""
    k_l, k_g = field_mat(lq, L_KL, 12), field_mat(lq, L_KG, 4)
    limits, cmd = field_mat(lq, L_LIMITS, 4), field_vec(lq, L_CMD)
    psi_r = reference_yaw(x, r)
    for j in range(4):
        klx = 0.0
        for i in range(12):
            klx += k_l[j, i] * x[i]
        kgr = 0.0
        for i in range(4):
            kgr += k_g[j, i] * (r[i] if i != 3 else psi_r)
        if r.shape[0] > 4:  # a feed-forward u_ff after [X Y Z psi] (quadsim.controllers.feedforward)
            kgr += r[4 + j]
        cmd[j] = clip(limits[U_EQ, j] + klx + kgr, limits[U_MIN, j], limits[U_MAX, j])
    return cmd


@njit(**JIT)
def lqr_step(t, x, r, lq, unused):
    """:func:`lqr_command` in the signature of a compiled step (t, x, r, b, c) -> u."""
    return lqr_command(x, r, lq)


# --------------------------------------------------------------------------------------------
# Predictor bank: Eqs. (14)-(15) / (23)-(24) for M models at once
# --------------------------------------------------------------------------------------------

#: Width of the predictor's padded rows (``zoh_t``, ``xnew``): 12 states and 4 zeros, so its
#: loop over the rows has a trip count that is a whole number of vectors (2 x 8 doubles).
LANES = 16

#: Fields of a PredictorBank's packed buffer: state, constants, scratch.
BANK_FIELDS = ("xhat", "omega", "theta", "sigma", "sigma_u", "xtilde",
               "zoh", "gradient", "params", "g", "xnew", "zoh_t", "gradient_t", "rate", "drive")
(B_XHAT, B_OMEGA, B_THETA, B_SIGMA, B_SIGMA_U, B_XTILDE,
 B_ZOH, B_GRADIENT, B_PARAMS, B_G, B_XNEW, B_ZOH_T, B_GRADIENT_T, B_RATE, B_DRIVE) = range(len(BANK_FIELDS))
#: Entries of the bank's ``params`` field.
#: ``gamma_matched`` is the gain of theta and sigma (command per state unit, command): Gamma u_ref^2
#: in ctrl units (u_ref = Design.command_unit), so the loop is the same in any command unit.
BANK_PARAMS = ("gamma", "dt", "omega_lo", "omega_hi", "theta_max", "sigma_max", "sigma_u_max", "eps",
               "gamma_matched")
(BP_GAMMA, BP_DT, BP_OMEGA_LO, BP_OMEGA_HI, BP_THETA, BP_SIGMA, BP_SIGMA_U, BP_EPS,
 BP_GAMMA_MATCHED) = range(len(BANK_PARAMS))


def model_lanes(m: int) -> int:
    """How many numbers the bank's per-estimate-row fields (omega, sigma, a column of theta,
    drive) take for m models: 4 m rounded up to a whole number of 8-double vectors, so their
    vectorised loops (:func:`adapt`) have no scalar remainder. The numbers past 4 m are padding:
    no result reads them."""
    return 8 * ((4 * m + 7) // 8)


def bank_shapes(m: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the bank's packed fields for m models, in :data:`BANK_FIELDS` order, with
    W = :func:`model_lanes` (m) (the first 4 m entries of a W-field are models i, j = 4 i + j):

    omega (W,), sigma (W,): the (M, 4) estimates (:func:`bank_views`), then padding;
    theta (12, W): theta stored column by column, theta_i[j, k] at [k, 4 i + j], so that one
    column k of every model's theta is adjacent numbers: :func:`adapt` projects and sums it in
    vector lanes (:func:`theta_view` and :func:`field_theta` are the (M, 4, 12) view everyone else
    uses);
    zoh (12, 24) = [Phi | Gamma_d B | Gamma_d B_u], the predictor's zero-order hold over dt;
    gradient (12, 12) = [B^T P; B_u^T P], the rows that turn xtilde into the adaptation gradients;
    g (M, 4): scratch; xnew (LANES,): scratch, the new predictor state of one model;
    zoh_t (24, LANES) = zoh transposed (exact copies of its entries) in its first 12 columns and
    zeros in the rest, read as one contiguous vector by :func:`advance`: column k of zoh is 12
    adjacent numbers (padded to LANES), so the 12 rows' sums run side by side, in vector lanes;
    gradient_t (12, LANES) = gradient transposed and padded, the same for :func:`adapt`;
    rate (2 W + 8 M,): scratch, the adaptation rates of omega (W), sigma (W: -Gamma_m B^T P
    xtilde_i, also theta's rate per unit of x) and sigma_u (8 M), each as its field is laid out,
    for :func:`adapt`'s projection loops (the padding's rates stay 0);
    drive (W,): scratch, theta_i x + sigma_i after :func:`adapt` (:func:`matched`), then the
    predictors' drive (:func:`advance`).
    """
    w = model_lanes(m)
    shapes = [(m, 12), (w,), (12, w), (w,), (m, 8), (m, 12),
              (12, 24), (12, 12), (len(BANK_PARAMS),), (m, 4), (LANES,), (24, LANES), (12, LANES), (2 * w + 8 * m,),
              (w,)]
    return dict(zip(BANK_FIELDS, shapes))


def bank_arrays(views: dict[str, np.ndarray], m: int) -> dict[str, np.ndarray]:
    """The bank's packed views (:class:`PackedArrays`) with the padded fields as the arrays they
    hold: omega, sigma and drive (M, 4), theta (M, 4, 12) (numpy views: writes go to the buffer)."""
    out = dict(views)
    for name in ("omega", "sigma", "drive"):
        out[name] = views[name][: 4 * m].reshape(m, 4)
    out["theta"] = theta_view(views["theta"], m)
    return out


def theta_view(theta_t: np.ndarray, m: int) -> np.ndarray:
    """The bank's theta field (12, W), stored column by column, as the (M, 4, 12) array
    theta_i[j, k] (a numpy view: writes go to the field)."""
    w = theta_t.shape[1]
    return as_strided(theta_t, shape=(m, 4, 12), strides=(32, 8, 8 * w))


@njit(inline="always", **JIT)
def bank_models(b):
    """M, the number of models of the bank b (from its xhat field, (M, 12))."""
    return (int(b[B_XHAT + 1]) - int(b[B_XHAT])) // 12


@njit(inline="always", **JIT)
def field_models(b, i, m, cols):
    """The first m * cols numbers of field i as an (m, cols) matrix (a padded field)."""
    a = int(b[i])
    return as_strided(b[a : a + m * cols], shape=(m, cols), strides=(8 * cols, 8))


@njit(inline="always", **JIT)
def field_theta(b, i, m):
    """The theta field i of the bank b (stored (12, W), column by column) as the (M, 4, 12)
    view theta_i[j, k] (:func:`theta_view`)."""
    a, e = int(b[i]), int(b[i + 1])
    w = (e - a) // 12
    return as_strided(b[a:e], shape=(m, 4, 12), strides=(32, 8, 8 * w))


@njit(inline="always", **JIT)
def bank_views(b):
    """The bank buffer's fields as arrays, in :data:`BANK_FIELDS` order (omega and sigma (M, 4),
    theta (M, 4, 12): without their padding)."""
    m = bank_models(b)
    return (field_mat(b, B_XHAT, 12), field_models(b, B_OMEGA, m, 4), field_theta(b, B_THETA, m),
            field_models(b, B_SIGMA, m, 4), field_mat(b, B_SIGMA_U, 8), field_mat(b, B_XTILDE, 12),
            field_mat(b, B_ZOH, 24), field_mat(b, B_GRADIENT, 12), field_vec(b, B_PARAMS),
            field_mat(b, B_G, 4), field_vec(b, B_XNEW))


@njit(**JIT)
def prediction_error(x, xhat, xtilde):
    """xtilde_i = xhat_i - x for every model i (into ``xtilde``)."""
    for i in range(xhat.shape[0]):
        for j in range(12):
            xtilde[i, j] = xhat[i, j] - x[j]


@njit(inline="always", **JIT)
def gradient_lanes(gt, xt, out):
    """out[j] = sum_k gradient[j, k] xt[k] for the LANES rows j of the padded ``gradient_t`` (flat,
    (12, LANES)): [B^T P; B_u^T P] xt in rows 0..11, each sum from 0.0 in the order k = 0, 1, ...
    (as :func:`hold_lanes`, vectorised over j; rows 12.. are padding)."""
    for j in range(LANES):
        a = 0.0
        for k in range(12):
            a += gt[LANES * k + j] * xt[k]
        out[j] = a


@njit(inline="always", **JIT)
def project_theta(theta_t, rate_unit, x, dt, lo, hi, eps, out):
    """The projected update of every theta_i (Eq. 15/24) and then theta_i x, in one pass:

        theta_i[j, k] <- bounded_update(theta_i[j, k], rate_unit[l] x[k], dt, lo, hi, eps)
        out[l] = sum_k theta_i[j, k] x[k]        (the new theta; l = 4 i + j)

    ``theta_t`` is the bank's theta field, flat (12 x W, column k of every model's theta
    adjacent), ``rate_unit`` (W,) is -Gamma_m (B^T P xtilde_i)_j, ``out`` (W,) (W =
    :func:`model_lanes` (M): the padding's rates are 0 and its sums not used). For each
    column k the loop over l runs in vector lanes: each estimate gets :func:`bounded_select`
    (exactly :func:`bounded_update`) of its own rate, the product rate_unit[l] * x[k] that the
    rate was before, and each out[l] sums from 0.0 in the order k = 0, 1, ..., as
    :func:`matched` does: the same bits as the update estimate by estimate followed by matched."""
    c, hh, thr, inner, omi = projection_box(lo, hi, eps)
    n = out.shape[0]
    for p in range(n):
        out[p] = 0.0
    for k in range(12):
        xk = x[k]
        o = n * k
        for p in range(n):
            t = bounded_select(theta_t[o + p], rate_unit[p] * xk, dt, lo, hi, c, hh, thr, inner, omi)
            theta_t[o + p] = t
            out[p] += t * xk


@njit(**JIT)
def adapt(x, v_prev, b):
    """One Euler step of the adaptation laws of the bank ``b``, Eq. (15)/(24), projected and clipped:

        omega_i   += dt Gamma Proj(omega_i,   -(B^T P xtilde_i) * v_i)     (diagonal omega)
        theta_i   += dt Gamma_m Proj(theta_i, -(B^T P xtilde_i) x^T)
        sigma_i   += dt Gamma_m Proj(sigma_i, -(B^T P xtilde_i))
        sigma_u_i += dt Gamma Proj(sigma_u_i, -(B_u^T P xtilde_i))

    from the bank's current xtilde and the inputs v_prev (M, 4) that drove the predictors to it;
    the bank's ``g`` receives B^T P xtilde_i and its ``drive`` the matched terms theta_i x +
    sigma_i of the new estimates (:func:`matched`, bit for bit). Gamma_m = Gamma u_ref^2
    (``gamma_matched``; Gamma itself when the commands are in design units, u_ref = 1).

    First the rates of omega, sigma and sigma_u, into the bank's ``rate`` scratch (laid out as
    those fields), then each field's projected updates as one flat loop (:func:`project`), and
    theta's, with theta_i x, column by column (:func:`project_theta`: its rate is sigma's
    times x[k], computed in the loop). LLVM vectorises those loops; every estimate gets exactly
    :func:`bounded_update` of its own rate, so the bits are those of the update done estimate by
    estimate (a test checks that, with inf and NaN).
    """
    xtilde, g, params = field_mat(b, B_XTILDE, 12), field_mat(b, B_G, 4), field_vec(b, B_PARAMS)
    gradient_t, rate, lanes = field_vec(b, B_GRADIENT_T), field_vec(b, B_RATE), field_vec(b, B_XNEW)
    gam, dt, eps = params[BP_GAMMA], params[BP_DT], params[BP_EPS]
    gam_m = params[BP_GAMMA_MATCHED]
    m = xtilde.shape[0]
    omega, theta, sigma, drive = (field_vec(b, B_OMEGA), field_vec(b, B_THETA), field_vec(b, B_SIGMA),
                                  field_vec(b, B_DRIVE))
    w = drive.shape[0]  # model_lanes(m): 4 m and padding
    rw, rs, ru = rate[:w], rate[w : 2 * w], rate[2 * w : 2 * w + 8 * m]
    for i in range(m):
        # The 12 gradient rows in vector lanes (gradient_lanes: each sum in its own order, as before).
        gradient_lanes(gradient_t, xtilde[i], lanes)
        g[i, 0] = lanes[0]
        g[i, 1] = lanes[1]
        g[i, 2] = lanes[2]
        g[i, 3] = lanes[3]
        s0, s1, s2, s3, s4, s5, s6, s7 = (lanes[4], lanes[5], lanes[6], lanes[7], lanes[8], lanes[9],
                                          lanes[10], lanes[11])
        for j in range(4):
            ng = -gam * g[i, j]
            rw[4 * i + j] = ng * v_prev[i, j]
            rs[4 * i + j] = -gam_m * g[i, j]
        o = 8 * i
        ru[o] = -gam * s0
        ru[o + 1] = -gam * s1
        ru[o + 2] = -gam * s2
        ru[o + 3] = -gam * s3
        ru[o + 4] = -gam * s4
        ru[o + 5] = -gam * s5
        ru[o + 6] = -gam * s6
        ru[o + 7] = -gam * s7
    th, sg, su = params[BP_THETA], params[BP_SIGMA], params[BP_SIGMA_U]
    project(omega, rw, dt, params[BP_OMEGA_LO], params[BP_OMEGA_HI], eps)
    project_theta(theta, rs, x, dt, -th, th, eps, drive)
    project(sigma, rs, dt, -sg, sg, eps)
    project(field_vec(b, B_SIGMA_U), ru, dt, -su, su, eps)
    for p in range(w):
        drive[p] = drive[p] + sigma[p]


@njit(**JIT)
def matched(x, theta, sigma, out):
    """theta_i x + sigma_i (M, 4) into ``out``: the matched uncertainty estimate without omega."""
    for i in range(theta.shape[0]):
        for j in range(4):
            s = 0.0
            for k in range(12):
                s += theta[i, j, k] * x[k]
            out[i, j] = s + sigma[i, j]


@njit(**JIT)
def predict(x, v, xhat, omega, theta, sigma, sigma_u, zoh_t, drive, xnew):
    """Advance every predictor by dt, Eq. (14)/(23) under a zero-order hold (exact for A_m):

        xhat_i <- Phi xhat_i + Gamma_d B (omega_i v_i + theta_i x + sigma_i) + Gamma_d B_u sigma_u_i

    with Phi = exp(A_m dt), Gamma_d = int_0^dt exp(A_m s) ds (``zoh`` = [Phi | Gamma_d B |
    Gamma_d B_u], passed as its padded transpose ``zoh_t``, flat), using the estimates just
    adapted; ``drive`` (M, 4) and ``xnew`` (LANES,) are scratch.
    """
    matched(x, theta, sigma, drive)
    advance(v, xhat, omega, sigma_u, zoh_t, drive, xnew)


@njit(inline="always", **JIT)
def hold_lanes(zt, xh, dr, su, out):
    """out[j] = (Phi xh)_j + (Gamma_d B dr)_j + (Gamma_d B_u su)_j for the LANES rows j of the
    padded ``zoh_t`` (flat, (24, LANES)): each of the three sums starts at 0.0 and adds its terms
    in the order k = 0, 1, ..., then they are added left to right, as a row-by-row product does.
    The loop over j is the inner one (the sums over k are unrolled into it), with a constant trip
    count too long for LLVM to unroll: its loop vectoriser then runs the rows in vector lanes
    (numba leaves the straight-line SLP vectoriser off). Rows 12.. are padding (zeros times the
    state: not used)."""
    for j in range(LANES):
        a = 0.0
        for k in range(12):
            a += zt[LANES * k + j] * xh[k]
        bb = 0.0
        for k in range(4):
            bb += zt[LANES * (12 + k) + j] * dr[k]
        c = 0.0
        for k in range(8):
            c += zt[LANES * (16 + k) + j] * su[k]
        out[j] = a + bb + c


@njit(**JIT)
def advance(v, xhat, omega, sigma_u, zoh_t, drive, xnew):
    """:func:`predict` with ``drive`` (M, 4) already holding theta_i x + sigma_i (:func:`matched`);
    ``drive`` is overwritten. ``zoh_t`` is the bank's ``zoh_t`` field as one flat vector
    (24*LANES,), ``xnew`` its scratch (LANES,): each model's new state is summed there
    (:func:`hold_lanes`), then copied into xhat."""
    for i in range(xhat.shape[0]):
        for j in range(4):
            drive[i, j] = omega[i, j] * v[i, j] + drive[i, j]
        hold_lanes(zoh_t, xhat[i], drive[i], sigma_u[i], xnew)
        for j in range(12):
            xhat[i, j] = xnew[j]


@njit(**JIT)
def reset_estimates(i, omega, theta, sigma, sigma_u):
    """Restart model i's estimates from their priors: omega = 1, theta = sigma = sigma_u = 0."""
    omega[i, :] = 1.0
    theta[i, :, :] = 0.0
    sigma[i, :] = 0.0
    sigma_u[i, :] = 0.0


# Entry points of PredictorBank's methods (one buffer argument each).


@njit(**JIT)
def bank_error(x, b):
    xhat, _, _, _, _, xtilde, _, _, _, _, _ = bank_views(b)
    prediction_error(x, xhat, xtilde)


@njit(**JIT)
def bank_adapt(x, v_prev, b):
    adapt(x, v_prev, b)


@njit(**JIT)
def bank_matched(x, b, out):
    _, _, theta, sigma, _, _, _, _, _, _, _ = bank_views(b)
    matched(x, theta, sigma, out)
    return out


@njit(**JIT)
def bank_predict(x, v, b):
    xhat, omega, theta, sigma, sigma_u, _, _, _, _, g, xnew = bank_views(b)
    predict(x, v, xhat, omega, theta, sigma, sigma_u, field_vec(b, B_ZOH_T), g, xnew)


@njit(**JIT)
def bank_reset_model(i, b):
    _, omega, theta, sigma, sigma_u, _, _, _, _, _, _ = bank_views(b)
    reset_estimates(i, omega, theta, sigma, sigma_u)


# --------------------------------------------------------------------------------------------
# Adaptive controller: switching (27), control law (16)-(17)/(25)-(26), applied inputs
# --------------------------------------------------------------------------------------------

#: Fields of an AdaptiveController's packed buffer: state, constants, scratch.
CTRL_FIELDS = ("u", "v", "cost_int", "cost", "cmd", "mode",
               "beta", "beta_inv_t", "k_l", "k_g", "unmatched_gain", "limits", "params", "work")
(C_U, C_V, C_COST_INT, C_COST, C_CMD, C_MODE,
 C_BETA, C_BETA_INV_T, C_KL, C_KG, C_UG, C_LIMITS, C_PARAMS, C_WORK) = range(len(CTRL_FIELDS))
#: Entries of the ``mode`` field (mutable): active model index, time of the last switch [s].
M_ACTIVE, M_LAST_SWITCH = range(2)
#: Entries of the controller's ``params`` field.
CTRL_PARAMS = ("dt", "law_l1", "unmatched_dc", "k_filter", "c1", "c2", "decay", "dwell", "hysteresis",
               "reset_predictor", "reset_estimates", "warmup", "settle", "floor")
(CP_DT, CP_LAW_L1, CP_DC, CP_K_FILTER, CP_C1, CP_C2, CP_DECAY, CP_DWELL, CP_HYSTERESIS,
 CP_RESET_PREDICTOR, CP_RESET_ESTIMATES, CP_WARMUP, CP_SETTLE, CP_FLOOR) = range(len(CTRL_PARAMS))


def controller_shapes(m: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the adaptive controller's packed fields for m models, in :data:`CTRL_FIELDS`
    order; limits (3, 4) = rows u_eq, u_min, u_max; work (2, 4): scratch."""
    shapes = [(m, 4), (m, 4), (m,), (m,), (4,), (2,),
              (m, 4, 4), (m, 4, 4), (4, 12), (4, 4), (4, 8), (3, 4), (len(CTRL_PARAMS),), (2, 4)]
    return dict(zip(CTRL_FIELDS, shapes))


@njit(inline="always", **JIT)
def controller_views(c):
    """The controller buffer's fields as arrays, in :data:`CTRL_FIELDS` order."""
    return (field_mat(c, C_U, 4), field_mat(c, C_V, 4), field_vec(c, C_COST_INT), field_vec(c, C_COST),
            field_vec(c, C_CMD), field_vec(c, C_MODE), field_cube(c, C_BETA, 4, 4),
            field_cube(c, C_BETA_INV_T, 4, 4), field_mat(c, C_KL, 12), field_mat(c, C_KG, 4),
            field_mat(c, C_UG, 8), field_mat(c, C_LIMITS, 4), field_vec(c, C_PARAMS), field_mat(c, C_WORK, 4))


@njit(**JIT)
def switch(t, x, xtilde, cost_int, cost, mode, params, xhat, omega, theta, sigma, sigma_u):
    """Eq. (27): J_i = c1 |xtilde_i|^2 + c2 int exp(-c3 (t - tau)) |xtilde_i|^2 dtau, the integral by
    an exact decay per step. From the warm-up time t >= warmup [s] on and past the dwell time, switch to the model with the lowest J if it beats
    the active model's by the hysteresis factor; the new model's predictor restarts at the plant
    state (xhat = x) and, by default, its estimates at their priors. With ``settle`` (and the
    estimates reset), the model switched to settles for the dwell time: its integral only decays
    then, its own error from the priors is not added (SwitchingRule). Returns True when it reset
    a model's estimates (so theta_i x + sigma_i computed before is stale for that model)."""
    m = xtilde.shape[0]
    active = int(mode[M_ACTIVE])
    settling = (params[CP_SETTLE] != 0.0 and params[CP_RESET_ESTIMATES] != 0.0
                and t - mode[M_LAST_SWITCH] < params[CP_DWELL])
    for i in range(m):
        e2 = 0.0
        for j in range(12):
            e2 += xtilde[i, j] * xtilde[i, j]
        cost_int[i] *= params[CP_DECAY]
        if not (settling and i == active):
            cost_int[i] += params[CP_DT] * e2
        cost[i] = params[CP_C1] * e2 + params[CP_C2] * cost_int[i]
    best = 0  # as np.argmin: the first minimum, or the first NaN
    for i in range(1, m):
        if cost[i] < cost[best] or (math.isnan(cost[i]) and not math.isnan(cost[best])):
            best = i
    if best == active or t - mode[M_LAST_SWITCH] < params[CP_DWELL] or t < params[CP_WARMUP]:
        return False
    # Only when the active model's cost exceeds the floor: below it every model explains the
    # data and the ratio of two costs is numerical noise (SwitchingRule.floor).
    if cost[best] < params[CP_HYSTERESIS] * cost[active] and cost[active] > params[CP_FLOOR]:
        mode[M_ACTIVE] = best
        mode[M_LAST_SWITCH] = t
        if params[CP_RESET_PREDICTOR] != 0.0:
            xhat[best, :] = x
        if params[CP_RESET_ESTIMATES] != 0.0:
            reset_estimates(best, omega, theta, sigma, sigma_u)
            return True
        # The new model's filter state is already its applied input v_best: bumpless.
    return False


@njit(inline="always", **JIT)
def active_law(a, x, r, g, sigma_u, omega, u, k_g, ug, k_l, beta, limits, params, base, target, cmd):
    """Steps 3-4 of :func:`adaptive_command` for the active model a: its law in model coordinates,
    target = K_g r - (theta_a x + sigma_a) [- H_m^-1 H_um sigma_u_a at DC] (g holds theta_i x +
    sigma_i), the L1 filter u_a' = K (target - omega_a u_a) by its exact zero-order hold per channel
    (Eqs. 16-17/25-26) or u_a = target / omega_a (CE); then base = u_eq + K_l x and the saturated
    command cmd = clip(beta_a (base + u_a)) [V^2]. Shared by every adaptive kernel."""
    psi_r = reference_yaw(x, r)
    for j in range(4):
        kgr = 0.0
        for k in range(4):
            kgr += k_g[j, k] * (r[k] if k != 3 else psi_r)
        if r.shape[0] > 4:  # a feed-forward u_ff after [X Y Z psi] (quadsim.controllers.feedforward)
            kgr += r[4 + j]
        target[j] = kgr - g[a, j]
    if params[CP_DC] != 0.0:
        for j in range(4):
            s = 0.0
            for k in range(8):
                s += ug[j, k] * sigma_u[a, k]
            target[j] = target[j] - s
    dt = params[CP_DT]
    for j in range(4):
        w = omega[a, j]
        if params[CP_LAW_L1] != 0.0:
            decay = math.exp(-(params[CP_K_FILTER] * w) * dt)
            u[a, j] = decay * u[a, j] + (1.0 - decay) * (target[j] / w)
        else:
            u[a, j] = target[j] / w
    for j in range(4):
        s = 0.0
        for k in range(12):
            s += k_l[j, k] * x[k]
        base[j] = limits[U_EQ, j] + s
    for j in range(4):
        s = 0.0
        for k in range(4):
            s += beta[a, j, k] * (base[k] + u[a, k])
        cmd[j] = clip(s, limits[U_MIN, j], limits[U_MAX, j])


@njit(**JIT)
def adaptive_command(t, x, r, b, c):
    """One control step of :class:`quadsim.controllers.adaptive.AdaptiveController` from the bank's
    buffer ``b`` and the controller's ``c``; returns the command (4,) [V^2] (the ``cmd`` field).

    1. prediction errors and adaptation of every model (Eq. 15/24);
    2. with several models, the switching costs and rule (Eq. 27);
    3. the active model a's law in its coordinates, target = K_g r - (theta_a x + sigma_a)
       [- H_m^-1 H_um sigma_u_a at DC]: the L1 filter u_a' = K (target - omega_a u_a) advanced by
       its exact zero-order hold per channel (Eqs. 16-17/25-26), or u_a = target / omega_a (CE);
    4. u_cmd = clip(beta_a (u_eq + K_l x + u_a)), and every model's applied input
       v_i = beta_i^-1 u_cmd - u_eq - K_l x; inactive models' filters follow their v_i;
    5. every predictor advances with its v_i (Eq. 14/23).
    """
    xhat, omega, theta, sigma, sigma_u, xtilde, zoh, gradient, bparams, g, xnew = bank_views(b)
    (u, v, cost_int, cost, cmd, mode, beta, beta_inv_t, k_l, k_g, ug, limits, params,
     work) = controller_views(c)
    base, target = work[0], work[1]
    m = u.shape[0]

    drive = field_models(b, B_DRIVE, m, 4)

    prediction_error(x, xhat, xtilde)
    # theta_i x + sigma_i of every model, once, into drive: the active one's law and every
    # predictor use it (adapt computes it with the update; again if the switch reset a model).
    adapt(x, v, b)
    if m > 1:
        if switch(t, x, xtilde, cost_int, cost, mode, params, xhat, omega, theta, sigma, sigma_u):
            matched(x, theta, sigma, drive)
    a = int(mode[M_ACTIVE])

    active_law(a, x, r, drive, sigma_u, omega, u, k_g, ug, k_l, beta, limits, params, base, target, cmd)
    # The applied input in every model's coordinates.
    for i in range(m):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += cmd[k] * beta_inv_t[i, k, j]
            v[i, j] = s - base[j]
            if i != a:
                u[i, j] = v[i, j]  # inactive filters follow their applied input
    advance(v, xhat, omega, sigma_u, field_vec(b, B_ZOH_T), drive, xnew)
    return cmd


#: Columns of a row written by :func:`adaptive_record`.
RECORD_ACTIVE, RECORD_PE, RECORD_OMEGA, RECORD_SIGMA, RECORD_J = 0, 1, slice(2, 6), slice(6, 10), 10


@njit(**JIT)
def adaptive_record(row, b, c):
    """The controller's signals after a step into ``row`` (10 + M,): active model a, |xtilde_a|
    (prediction error), omega_hat_a (4), sigma_hat_a (4), the costs J (M)."""
    _, omega, _, sigma, _, xtilde, _, _, _, _, _ = bank_views(b)
    a = int(field_vec(c, C_MODE)[M_ACTIVE])
    cost = field_vec(c, C_COST)
    row[RECORD_ACTIVE] = a
    s = 0.0
    for j in range(12):
        s += xtilde[a, j] * xtilde[a, j]
    row[RECORD_PE] = math.sqrt(s)
    for j in range(4):
        row[2 + j] = omega[a, j]
        row[6 + j] = sigma[a, j]
    for i in range(cost.shape[0]):
        row[RECORD_J + i] = cost[i]
