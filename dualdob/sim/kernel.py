r"""The inner loop of the multi-rate platform simulation, as plain Python (no numba here).

Everything the loop remembers lives in one flat float64 state vector ``xs`` (layout:
:class:`dualdob.sim.loop.LoopSetup`), so the same kernel serves the time-domain runs
(in chunks, for a progress bar) and the exact stability test (the monodromy matrix is
built column by column by running one CCD frame from each unit state).

**One source, two engines.** This module is the only source of the kernel. It imports
nothing but numpy, so it can be *interpreted* as it stands (``run_loop(...)`` here is plain
Python, fine for the ~1500 steps of a monodromy matrix; its per-step cost is in the record of
``bench/bench_sim.py``).
:mod:`dualdob.sim.compiled` builds the numba versions (``njit(cache=True)``) from these very
functions: it re-creates each function of :data:`KERNEL_FUNCTIONS` from its code object
with a new globals mapping in which those names are the jitted dispatchers, and jits it. The
simulation (:func:`dualdob.sim.loop.run_setup`) always runs
the compiled kernel; :func:`dualdob.sim.stability.monodromy_matrix` chooses. The source
must therefore stay in the numba subset (scalars, numpy arrays, ``range`` loops), and it
touches its array arguments only by indexing and ``.shape[0]``, so the interpreted engine
may pass them as ``memoryview`` objects (elements come out as Python floats, faster than
numpy scalars). Interpreting it gives bit-identical floating-point results (the same
IEEE double operations in the same order; numba does not contract to FMA or reassociate
without ``fastmath``).

Timing of fast step ``k`` (``t_k = k / fast_hz``), in this order:

1. the plant outputs at ``t_k`` (state ``x_k``; the command held over ``[t_{k-1}, t_k)``):
   ``th_p = C x``, ``w_p = C A x``, ``a_p = C A^2 x + (C A B) u_{k-1}``;
2. the base disturbance is added (``th = th_p + th_d``, ``w = w_p + th_d'``,
   ``a = a_p + th_d''``) and the accelerometer and gyro are sampled (noise, ADC);
3. on a CCD frame (``k`` a multiple of ``ratio``): ``th(t_k)`` enters the CCD shift
   register and the sample taken ``latency`` frames ago comes out (+ centroid noise);
   then ``Cp``, ``Cfp`` and ``Cfp Gp~`` (its model delay as a second shift register) give
   the velocity command ``v``, held until the next frame;
4. ``r_a = Cv (v - w_m)``; ``u = Ca (r_a - a_m) - Cfa a_m + (Cfa Ga~) u``, solved exactly
   for ``u`` (the direct feedthrough ``g`` of ``Cfa Ga~`` makes it algebraic):
   ``u = (Ca(.) - Cfa a_m + F) / (1 - g)`` with ``F`` the free response of ``Cfa Ga~``;
5. saturation and DAC quantisation of ``u``; ``u`` is applied at ``t_k`` with no
   computation delay and held (zero-order hold) until ``t_{k+1}``: ``x_{k+1} = Ad x_k + Bd u_k``.

Filters are cascades of second-order sections in transposed direct form II.
"""

from __future__ import annotations

import numpy as np

__all__ = ["run_loop", "MODE_CLOSED", "MODE_VELOCITY", "MODE_OPEN", "N_OUT", "KERNEL_FUNCTIONS"]

#: Position, velocity and acceleration loops closed (the disturbance test).
MODE_CLOSED = 0
#: Velocity command ``v`` from ``v_ext`` (position loop open): the velocity-object experiment.
MODE_VELOCITY = 1
#: Command ``u`` from ``u_ext`` (all loops open): the acceleration-object experiment.
MODE_OPEN = 2
#: Columns of the output array: th, u, a_m, w_m, v, th_m.
N_OUT = 6
#: The functions :mod:`dualdob.sim.compiled` compiles (every function of this module).
KERNEL_FUNCTIONS = ("_sos_affine", "_sos_step", "_quant", "run_loop")


def _sos_affine(sos, xs, zoff, s0, s1):
    """Output of sections ``s0:s1`` as ``g * x + f``: returns (f, g); state unchanged."""
    f = 0.0
    g = 1.0
    for i in range(s0, s1):
        z = zoff + 2 * (i - s0)
        f = sos[i, 0] * f + xs[z]
        g = sos[i, 0] * g
    return f, g


def _sos_step(sos, xs, zoff, s0, s1, x):
    """Filter one sample ``x`` through sections ``s0:s1`` (DF2T), updating the state."""
    y = x
    for i in range(s0, s1):
        z = zoff + 2 * (i - s0)
        xin = y
        y = sos[i, 0] * xin + xs[z]
        xs[z] = sos[i, 1] * xin - sos[i, 4] * y + xs[z + 1]
        xs[z + 1] = sos[i, 2] * xin - sos[i, 5] * y
    return y


def _quant(x, lsb):
    if lsb > 0.0:
        return lsb * np.floor(x / lsb + 0.5)
    return x


def run_loop(Ad, Bd, cvec, iparams, fparams, sos, fsec, foff, xs, k0,
             thd, wd, ad, na, nw, nth, u_ext, v_ext, out):
    """Run ``thd.size`` fast steps from global step ``k0``; ``xs`` is updated in place.

    Parameters
    ----------
    Ad, Bd : (n, n), (n,)
        ZOH-discretised plant ``Ga / s^2`` (state x, input u [V]).
    cvec : (3, n)
        Rows ``C``, ``C A``, ``C A^2``: angle, rate, acceleration of the mirror.
    iparams : int64 array
        ``[n_plant, ratio, latency, model_delay, mode, use_cfa, use_cfp, off_ccd,
        off_cg, off_misc]`` (offsets into ``xs``).
    fparams : float64 array
        ``[cab, u_sat, dac_lsb, lsb_a, lsb_w, lsb_th]`` (``cab`` = ``C A B``, the
        accelerometer's feedthrough of the held command; 0 or inf to disable limits).
    sos : (M, 6)
        All sections; filter ``j`` (Ca, Cv, Cfa, CfaGa, Cp, Cfp, CfpGp) uses rows
        ``fsec[j]:fsec[j+1]`` and state ``xs[foff[j]:...]``.
    thd, wd, ad, na, nw, u_ext, v_ext : (N,)
        Per fast step: base disturbance angle/rate/acceleration, accelerometer and gyro
        noise (incl. bias), external command/velocity command.
    nth : (N // ratio + 1,)
        CCD noise per frame, indexed by ``global_frame - k0 // ratio``.
    out : (N, 6)
        th, u, a_m, w_m, v, th_m at each step.
    """
    n = iparams[0]
    R = iparams[1]
    L = iparams[2]
    md = iparams[3]
    mode = iparams[4]
    use_cfa = iparams[5]
    use_cfp = iparams[6]
    off_ccd = iparams[7]
    off_cg = iparams[8]
    off_misc = iparams[9]
    cab = fparams[0]
    usat = fparams[1]
    dlsb = fparams[2]
    lsb_a = fparams[3]
    lsb_w = fparams[4]
    lsb_th = fparams[5]
    N = thd.shape[0]
    xn = np.empty(n)
    frame0 = k0 // R
    for kk in range(N):
        k = k0 + kk
        th_p = 0.0
        w_p = 0.0
        a_p = 0.0
        for i in range(n):
            th_p += cvec[0, i] * xs[i]
            w_p += cvec[1, i] * xs[i]
            a_p += cvec[2, i] * xs[i]
        a_p += cab * xs[off_misc + 1]
        th = th_p + thd[kk]
        a_m = _quant(a_p + ad[kk] + na[kk], lsb_a)
        w_m = _quant(w_p + wd[kk] + nw[kk], lsb_w)
        if k % R == 0:
            # CCD shift register: slot 0 newest ... slot L-1 oldest.
            if L > 0:
                th_m = xs[off_ccd + L - 1]
                for j in range(L - 1, 0, -1):
                    xs[off_ccd + j] = xs[off_ccd + j - 1]
                xs[off_ccd] = th
            else:
                th_m = th
            th_m = _quant(th_m + nth[k // R - frame0], lsb_th)
            xs[off_misc + 2] = th_m
            if mode == MODE_CLOSED:
                cp = _sos_step(sos, xs, foff[4], fsec[4], fsec[5], -th_m)
                v_fb = cp
                if use_cfp == 1:
                    cf = _sos_step(sos, xs, foff[5], fsec[5], fsec[6], th_m)
                    if md > 0:
                        ycg = xs[off_cg + md - 1]
                        v = v_fb - cf + ycg
                        s_out = _sos_step(sos, xs, foff[6], fsec[6], fsec[7], v)
                        for j in range(md - 1, 0, -1):
                            xs[off_cg + j] = xs[off_cg + j - 1]
                        xs[off_cg] = s_out
                    else:
                        f, g = _sos_affine(sos, xs, foff[6], fsec[6], fsec[7])
                        v = (v_fb - cf + f) / (1.0 - g)
                        _sos_step(sos, xs, foff[6], fsec[6], fsec[7], v)
                else:
                    v = v_fb
                xs[off_misc] = v
        if mode == MODE_VELOCITY:
            xs[off_misc] = v_ext[kk]
        v = xs[off_misc]
        if mode == MODE_OPEN:
            u = u_ext[kk]
        else:
            ra = _sos_step(sos, xs, foff[1], fsec[1], fsec[2], v - w_m)
            ca = _sos_step(sos, xs, foff[0], fsec[0], fsec[1], ra - a_m)
            if use_cfa == 1:
                cfa = _sos_step(sos, xs, foff[2], fsec[2], fsec[3], a_m)
                f, g = _sos_affine(sos, xs, foff[3], fsec[3], fsec[4])
                u = (ca - cfa + f) / (1.0 - g)
            else:
                u = ca
            u = u + u_ext[kk]
        if u > usat:
            u = usat
        elif u < -usat:
            u = -usat
        u = _quant(u, dlsb)
        if mode != MODE_OPEN and use_cfa == 1:
            _sos_step(sos, xs, foff[3], fsec[3], fsec[4], u)
        xs[off_misc + 1] = u
        for i in range(n):
            acc = Bd[i] * u
            for j in range(n):
                acc += Ad[i, j] * xs[j]
            xn[i] = acc
        for i in range(n):
            xs[i] = xn[i]
        out[kk, 0] = th
        out[kk, 1] = u
        out[kk, 2] = a_m
        out[kk, 3] = w_m
        out[kk, 4] = v
        out[kk, 5] = xs[off_misc + 2]
