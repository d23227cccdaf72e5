r"""Low-roundoff realisation of the exported sections for the plain-C reference code.

Why. In single precision a direct-form biquad (DF1, DF2T, hence the CMSIS f32 kernels)
whose poles sit close to ``z = 1`` loses accuracy: the roundoff is fed back through
``1 / A(z)``, whose gain is ``~ 1 / ((1 - r) sin(theta))``. The paper plant's 6.6 Hz pole
pair of ``CFA_GA`` at 5 kHz (``r = 0.9971``, ``theta = 0.0083 rad``) makes that ~1e3 in l2,
and the CMSIS ``arm_biquad_cascade_df2T_f32`` output is ~1e-4 of the peak away from exact
arithmetic. The C reference therefore runs the SAME sections (the same transfer function
per section, in the same order) in a different realisation.

Realisation ("delta-form state space with residual carry"). Each section
``H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`` is split as
``H = d + G`` with ``d = b0`` and a strictly proper ``G`` realised by ``(A, B, C)``:

* complex poles ``sigma +- j omega``: the normal (coupled) form
  ``A = [[sigma, -omega], [omega, sigma]]``, ``B = [g, 0]``;
* real poles ``p1 <= p2`` (also ``a2 = 0``): the triangular form
  ``A = [[p1, h], [0, p2]]``, ``h = 1 - p1`` (1 if ``p1 = 1``), ``B = [0, g]``: the pole
  nearer ``z = 1`` filters the input, the other one the output (this order gives the
  smaller bound below, ~3x for ``CA``);
* a first-order section: ``A = p``, ``B = g``;

``C`` follows from the partial fractions of ``G`` and ``g`` equalises ``|B| = |C|``. The
state is advanced in *delta form*, ``x[k+1] = x[k] + dx`` with ``dx = F x[k] + B v`` and
``F = A - I``: near ``z = 1`` the entries of ``F`` are small (here ``sigma - 1 = -2.9e-3``,
``omega = 7.7e-3``) and stored with full relative precision, so the coefficients keep the
poles to ``~u |F|`` instead of ``~u`` (u = 2^-24) and the products carry errors ``u |F x|``.
The remaining rounding, that of the sum ``x + dx`` (``u |x|``, the dominant one), is made
exact by Knuth's TwoSum: ``hi + lo = x + dx`` exactly, and the residual ``lo`` is added to
the next ``dx`` ("residual carry", first-order error feedback with unit coefficient). An
integrator (``p = 1``) has ``F = 0`` exactly. Coefficients per stage (9):
``{d, c1, c2, g1, g2, f11, f12, f21, f22}``; state per stage (4): ``{x1, x2, lo1, lo2}``.
One sample of one stage (what ``pfx_sos_ref`` does, in this order)::

    y   = d v + c1 x1 + c2 x2
    e1  = f11 x1 + f12 x2 + g1 v + lo1;   (x1, lo1) = TwoSum(x1, e1)
    e2  = f21 x1 + f22 x2 + g2 v + lo2;   (x2, lo2) = TwoSum(x2, e2)

with ``e2`` formed from the *old* ``x1`` (the C code keeps it in a temporary).

Error bound (:func:`reference_error_bound`, first order in ``u``, round to nearest,
``gamma_n = n u``). Write ``X = hi + lo`` for the represented state. TwoSum is exact, so
``X[k+1] = X + F X + B v + eps`` with the injected error
``|eps_i| <= gamma_m (sum_j |F_ij| M_j + |g_i| V + u M_i) + u sum_j |F_ij| M_j`` (rounding
of ``e_i``, ``m`` <= 4 its terms that are not exactly zero; and ``F lo``, omitted since
``dx`` is formed from ``hi``, ``|lo| <= u |x|``), and the output is off by
``|eta| <= gamma_m (|d| V + sum_j |c_j| M_j) + u sum_j |c_j| M_j`` (``m`` <= 3)
(``M_j = max |x_j|``, ``V = max |v|``, computed in float64 on the actual signal). The
errors reach the cascade output through ``t_{k,i} = C_k (zI - A_k)^-1 e_i prod_{j>k} H_j``
and ``h_{k+1..}`` respectively, and the input is rounded once (no error if it is already float32), so

    |y_float - y_exact| <= u max|x| ||h||_1 + sum_k [ sum_i ||t_{k,i}||_1 |eps_{k,i}| + ||h_{k+1..}||_1 |eta_k| ].

Valid without ``-ffast-math`` (TwoSum needs IEEE addition; the header refuses
``__FAST_MATH__``) and with ``FLT_EVAL_METHOD`` 0 (Cortex-M4F, x86-64 SSE); a fused
multiply-add in ``y``/``e_i`` only removes roundings.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

__all__ = ["REF_COEFS_PER_STAGE", "REF_STATE_PER_STAGE", "section_realization", "reference_coefficients", "reference_sos",
           "reference_filter", "reference_error_bound"]

REF_COEFS_PER_STAGE = 9
REF_STATE_PER_STAGE = 4


def section_realization(sec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, d)`` (2x2, 2, 2, scalar) of one section ``[b0, b1, b2, 1, a1, a2]`` (module docstring).

    A first-order section gives a 2x2 ``A`` with a zero second state.
    """
    b0, b1, b2, a0, a1, a2 = (float(v) for v in sec)
    if a0 != 1.0:
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
    d = b0
    A, B, C = np.zeros((2, 2)), np.zeros(2), np.zeros(2)
    if a2 == 0.0 and b2 == 0.0:  # first order: b0 + (b1 - b0 a1) z^-1 / (1 + a1 z^-1)
        p, r = -a1, b1 - b0 * a1
        g = np.sqrt(abs(r))
        A[0, 0] = p
        if g > 0:
            B[0], C[0] = g, r / g
        return A, B, C, d
    # strictly proper part (beta1 z + beta0) / (z^2 + a1 z + a2)
    beta1, beta0 = b1 - b0 * a1, b2 - b0 * a2
    disc = a1 * a1 / 4.0 - a2
    if disc < 0.0:  # complex pair: normal form, B = [g, 0]
        s, w = -a1 / 2.0, float(np.sqrt(-disc))
        A[:] = [[s, -w], [w, s]]
        # C (zI - A)^-1 [g, 0]^T = g (c1 (z - s) + c2 w) / den
        gc = np.array([beta1, (beta0 + beta1 * s) / w])
    else:  # real poles p1 >= p2: triangular, B = [0, g]
        q = float(np.sqrt(disc))
        p2, p1 = -a1 / 2.0 + q, -a1 / 2.0 - q
        if a2 == 0.0:
            p2, p1 = max(-a1, 0.0), min(-a1, 0.0)
        h = 1.0 - p1 if 1.0 - p1 > 1e-6 else 1.0
        A[:] = [[p1, h], [0.0, p2]]
        # C (zI - A)^-1 [0, g]^T = g (c1 h + c2 (z - p1)) / den
        gc = np.array([(beta0 + beta1 * p1) / h, beta1])
    nrm = float(np.linalg.norm(gc))
    g = np.sqrt(nrm) if nrm > 0 else 1.0
    if disc < 0.0:
        B[0] = g
    else:
        B[1] = g
    C[:] = gc / g
    return A, B, C, d


def reference_coefficients(sos: np.ndarray) -> np.ndarray:
    """The C reference coefficients, shape ``(n, 9)``: ``{d, c1, c2, g1, g2, f11, f12, f21, f22}`` per stage."""
    out = []
    for sec in np.asarray(sos, dtype=float):
        A, B, C, d = section_realization(sec)
        F = A - np.eye(2)
        if sec[2] == 0.0 and sec[5] == 0.0:
            F[1, 1] = 0.0  # first order: the unused second state stays 0
        out.append([d, C[0], C[1], B[0], B[1], F[0, 0], F[0, 1], F[1, 0], F[1, 1]])
    return np.array(out, dtype=float)


def reference_filter(coefs: np.ndarray, x: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """Run :func:`reference_coefficients` sections on ``x`` exactly as ``pfx_sos_ref`` does, in ``dtype``.

    A Python model of the C code; the tests compare it with the compiled C bit for bit. The C
    code runs every stage for one sample before the next sample; here each stage runs over the
    whole record before the next stage, which performs the same operations on the same operands
    in the same order (a stage's output at sample ``n`` depends only on its input up to ``n``),
    so the result is identical, and the products that involve no state (``g v``) and the output
    ``d v + c1 x1 + c2 x2`` are vectorised. The state recursion stays a Python loop (a state
    update depends on the previous one, so it cannot be vectorised over the record).
    """
    c = np.asarray(coefs, dtype=float).astype(dtype)
    v = np.asarray(x, dtype=float).astype(dtype)
    for d, c1, c2, g1, g2, f11, f12, f21, f22 in c:
        x1 = x2 = l1 = l2 = dtype(0.0)
        s1, s2 = [], []
        for a1, a2 in zip(g1 * v, g2 * v):   # scalars of dtype (a Python float would widen on numpy < 2)
            s1.append(x1)
            s2.append(x2)
            e1 = f11 * x1 + f12 * x2 + a1 + l1
            e2 = f21 * x1 + f22 * x2 + a2 + l2
            # two-sum: x + e exactly as the rounded sum plus the carried error
            t1 = x1 + e1
            z1 = t1 - x1
            l1 = (x1 - (t1 - z1)) + (e1 - z1)
            t2 = x2 + e2
            z2 = t2 - x2
            l2 = (x2 - (t2 - z2)) + (e2 - z2)
            x1, x2 = t1, t2
        v = d * v + c1 * np.array(s1, dtype=dtype) + c2 * np.array(s2, dtype=dtype)
    return v.astype(float)


def _impulse_len(A: np.ndarray, rest: np.ndarray) -> int:
    r = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    for s in rest:
        r = max(r, float(np.max(np.abs(np.roots(s[3:])))) if np.any(s[4:] != 0) else 0.0)
    r = min(r, 1 - 1e-9)
    return int(min(1 << 18, max(64, np.ceil(np.log(1e-13) / np.log(r)) + 64))) if r > 0 else 64


def _chain_impulse(b: np.ndarray, a: np.ndarray, rest: np.ndarray, n: int) -> np.ndarray:
    x = np.zeros(n)
    x[0] = 1.0
    y = scipy.signal.lfilter(b, a, x)
    return scipy.signal.sosfilt(rest, y) if len(rest) else y


def reference_error_bound(sos: np.ndarray, x: np.ndarray) -> float:
    """First-order bound of ``|y_float32 - y_exact|`` of the C reference on input ``x`` [output units].

    ``sos`` are the exported (f64) sections; derivation in the module docstring. The
    input-rounding term is dropped when every sample of ``x`` is a float32 value.
    """
    u = 2.0 ** -24
    sos = np.asarray(sos, dtype=float)
    x = np.asarray(x, dtype=float)
    eye = np.zeros((0, 6))
    n_all = _impulse_len(np.zeros((0, 0)), sos)
    exact_input = bool(np.all(x.astype(np.float32).astype(float) == x))
    total = 0.0 if exact_input else u * float(np.max(np.abs(x))) * float(np.sum(np.abs(_chain_impulse([1.0], [1.0], sos, n_all))))
    v = x
    coefs = reference_coefficients(sos)
    for k, sec in enumerate(sos):
        A, B, C, d = section_realization(sec)
        rest = sos[k + 1:] if k + 1 < len(sos) else eye
        # states in float64: X_i = e_i^T (zI - A)^-1 B v
        M = np.zeros(2)
        for i in range(2):
            if np.any(A[i] != 0) or B[i] != 0:
                bi, ai = scipy.signal.ss2tf(A, B[:, None], np.eye(2)[i:i + 1], np.zeros((1, 1)))
                M[i] = float(np.max(np.abs(scipy.signal.lfilter(bi[0], ai, v))))
        V = float(np.max(np.abs(v)))
        F = coefs[k, 5:].reshape(2, 2)
        n = _impulse_len(A, rest)
        for i in range(2):
            # terms of e_i = f_i,1 x1 + f_i,2 x2 + g_i v + lo_i that are not exactly zero: each
            # carries at most m roundings (its product and the m - 1 additions)
            terms = [abs(F[i, 0]) * M[0], abs(F[i, 1]) * M[1], abs(B[i]) * V, u * M[i]]
            m = sum(1 for w in (F[i, 0], F[i, 1], B[i]) if w != 0.0) + (M[i] > 0)
            eps = m * u * sum(terms) + u * (np.abs(F[i]) @ M)
            if eps == 0.0:
                continue
            bi, ai = scipy.signal.ss2tf(A, np.eye(2)[:, i:i + 1], C[None, :], np.zeros((1, 1)))
            total += eps * float(np.sum(np.abs(_chain_impulse(bi[0], ai, rest, n))))
        m = sum(1 for w in (d, C[0], C[1]) if w != 0.0)
        eta = m * u * (abs(d) * V + np.abs(C) @ M) + u * (np.abs(C) @ M)
        total += eta * float(np.sum(np.abs(_chain_impulse([1.0], [1.0], rest, n))))
        v = scipy.signal.sosfilt(sec[None, :], v)
    return float(total)


def reference_sos(coefs: np.ndarray) -> np.ndarray:
    """Sections (scipy layout) realised by reference coefficients, e.g. after float32 rounding.

    ``A = I + F`` (what the delta-form update computes), ``B, C, d`` as given; used for the
    coefficient-rounding response error of the ``_REF`` arrays.
    """
    out = []
    for d, c1, c2, g1, g2, f11, f12, f21, f22 in np.asarray(coefs, dtype=float):
        if c2 == 0.0 and g2 == 0.0 and f12 == 0.0 and f21 == 0.0 and f22 == 0.0:
            p = 1.0 + f11  # first order: d + c1 g1 z^-1 / (1 - p z^-1)
            out.append([d, c1 * g1 - d * p, 0.0, 1.0, -p, 0.0])
            continue
        A = np.eye(2) + np.array([[f11, f12], [f21, f22]])
        num, den = scipy.signal.ss2tf(A, np.array([[g1], [g2]]), np.array([[c1, c2]]), np.array([[d]]))
        out.append(list(num[0]) + list(den))
    return np.array(out, dtype=float)
