r"""Model structures beyond the paper's: ``modes:N`` and ``rational:NP/NZ``, their responses and
exact Jacobians, for the weighted ML fit of :mod:`dualdob.sysid.wls`.

Syntax of a structure (``--ga-form``; ``--gp-form rational:NP/NZ`` for the velocity object)::

    paper                        Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))    (dualdob.sysid.fit)
    modes:N[+spring][+lag][+delay]
    rational:NP/NZ[+delay]

``modes:N`` (N >= 0 resonance/anti-resonance pairs; the two-mass form is ``modes:1``)::

    rigid body:  Ga = K          prod_i Z_i(s) / P_i(s)  [/(Ta s + 1)] [e^{-s delay}]
    spring:      Ga = Ka s^2 / Q0(s) prod_i Z_i(s) / P_i(s)  [/(Ta s + 1)] [e^{-s delay}]

with the unit-DC quadratics ``Z_i = s^2/wz_i^2 + 2 zz_i s/wz_i + 1`` (anti-resonance ``wz_i``
[rad/s], damping ``zz_i`` [1]), ``P_i = s^2/wp_i^2 + 2 zp_i s/wp_i + 1`` (resonance ``wp_i``,
``zp_i``) and ``Q0 = s^2/w0^2 + 2 z0 s/w0 + 1`` (the suspension mode of a spring-mounted
mirror). ``K`` [rad/s^2/V] is the rigid-body acceleration gain (``1/J`` times the actuator
constant), ``Ka`` [rad/V] the spring form's gain (``Ga ~ Ka s^2`` below ``w0``), ``Ta`` [s] the
actuator lag, ``delay`` [s] a dead time. ``modes:0+spring+lag`` is the paper's form.

``rational:NP/NZ`` (as MATLAB ``tfest(data, NP, NZ)``): any proper rational
``G = (b_NZ s^NZ + ... + b_0) / (s^NP + a_{NP-1} s^{NP-1} + ... + a_0)``, ``NZ <= NP``, with a
monic denominator. Parameters ``b_k`` [unit of G (rad/s)^(NP-k)] and ``a_k`` [(rad/s)^(NP-k)].
The fit works in ``s' = s / w_ref`` (``w_ref`` the geometric mean of the band) so that the
coefficients are of comparable size; the map to the physical coefficients,
``b_k = b'_k w_ref^(NP-k)``, ``a_k = a'_k w_ref^(NP-k)``, is diagonal, so the covariance maps
exactly. ``integrator=True`` multiplies by ``1/s`` (``Gp~`` from the velocity object ``w/v``).

Derivatives. Every parameter enters one factor ``F`` of ``G``; ``dG/dθ = G d(log F)/dθ``::

    d log Q / dw = (-2 s^2/w^3 - 2 z s/w^2) / Q,   d log Q / dz = (2 s/w) / Q
    d log (Ta s + 1) / dTa = s / (Ta s + 1),        d log G / d delay = -s
    d G / d b'_k = s'^k / A,                        d G / d a'_k = -G s'^k / A

Each derivative is itself a proper rational (times the dead time), so with data sampled
through a zero-order hold the Jacobian column is the sampled response of that rational, exactly
(:func:`dualdob.discretize.zoh_frequency_response`; hold-and-sample is linear in the transfer
function). The dead time is applied to the sampled response as ``e^{-j w delay}`` (exact for a
whole number of samples, and the usual approximation otherwise).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from dualdob.discretize import zoh_frequency_response
from dualdob.lti import Rational

from .errors import IdentificationError
from .fit import sk_fit
from .quantity import hold_kernel

__all__ = ["Structure", "parse_structure", "structure_names", "structure_form", "rational_from_params",
           "response", "jacobian", "derivative_rationals", "start_points", "bounds", "pair_from_quadratic",
           "DELAY_NAME", "mode_frequencies", "rational_starts"]

DELAY_NAME = "delay"
_RE_MODES = re.compile(r"^modes:(\d+)((?:\+(?:spring|lag|delay))*)$")
_RE_RAT = re.compile(r"^rational:(\d+)/(\d+)((?:\+delay)?)$")


@dataclass(frozen=True)
class Structure:
    """A model structure (module docstring).

    Attributes
    ----------
    kind : {"modes", "rational"}
    n_modes : int
        Resonance/anti-resonance pairs of ``modes``.
    spring, lag, delay : bool
        Spring suspension (``Ka s^2 / Q0``), actuator lag ``1/(Ta s + 1)``, dead time.
    n_poles, n_zeros : int
        Orders of ``rational``.
    integrator : bool
        Multiply by ``1/s`` (``Gp~`` fitted as ``(w/v)/s``).
    w_ref : float
        Frequency scale [rad/s] of the ``rational`` coefficients while fitting.
    """

    kind: str
    n_modes: int = 0
    spring: bool = False
    lag: bool = False
    delay: bool = False
    n_poles: int = 0
    n_zeros: int = 0
    integrator: bool = False
    w_ref: float = 1.0

    @property
    def spec(self) -> str:
        """The structure written as on the command line."""
        if self.kind == "modes":
            return f"modes:{self.n_modes}" + "".join(f"+{k}" for k in ("spring", "lag", "delay") if getattr(self, k))
        return f"rational:{self.n_poles}/{self.n_zeros}" + ("+delay" if self.delay else "")

    @property
    def n_params(self) -> int:
        return len(structure_names(self))


def parse_structure(text: str, *, option: str = "identify.ga_form") -> Structure:
    """A :class:`Structure` from ``modes:N[+spring][+lag][+delay]`` or ``rational:NP/NZ[+delay]``.

    Parameters
    ----------
    text : str
        The structure's spec.
    option : str
        The field the errors name (:meth:`dualdob.errors.DualdobInputError.on`): ``"gp_form"``;
        by default identify's ``ga_form``, which every command spells as identify does.

    Raises
    ------
    IdentificationError
        Not of either syntax, ``NZ > NP``, a repeated suffix, or orders above 12.

    Examples
    --------
    >>> parse_structure("modes:1+lag").spec
    'modes:1+lag'
    >>> parse_structure("rational:4/2").n_params
    7
    """
    t = text.strip()
    m = _RE_MODES.match(t)
    if m:
        sfx = [x for x in m.group(2).split("+") if x]
        if len(set(sfx)) != len(sfx):
            raise IdentificationError.on(None, f"{{{option}}} {text}: a suffix is repeated; write e.g. modes:1+lag+delay")
        n = int(m.group(1))
        if n > 6:
            raise IdentificationError.on(None, f"{{{option}}} {text}: at most 6 mode pairs; use rational:NP/NZ for more")
        if n == 0 and "spring" not in sfx:
            raise IdentificationError.on(None, f"{{{option}}} {text}: modes:0 is a pure gain; write modes:0+spring(+lag) or modes:1")
        return Structure("modes", n_modes=n, spring="spring" in sfx, lag="lag" in sfx, delay="delay" in sfx)
    m = _RE_RAT.match(t)
    if m:
        npo, nz = int(m.group(1)), int(m.group(2))
        if nz > npo or npo < 1 or npo > 12:
            raise IdentificationError.on(None, f"{{{option}}} {text}: need 1 <= NP <= 12 and NZ <= NP (a proper rational), "
                                         "e.g. rational:4/2")
        return Structure("rational", n_poles=npo, n_zeros=nz, delay=bool(m.group(3)))
    raise IdentificationError.on(None, f"{{{option}}} {text!r}: expected paper, auto, modes:N[+spring][+lag][+delay] or "
                                 "rational:NP/NZ[+delay], e.g. modes:1 or rational:4/2")


def structure_names(st: Structure) -> tuple[str, ...]:
    """Parameter names, in the order of the parameter vector."""
    if st.kind == "modes":
        out = ["Ka", "w0", "z0"] if st.spring else ["K"]
        for i in range(1, st.n_modes + 1):
            out += [f"wz{i}", f"zz{i}", f"wp{i}", f"zp{i}"]
        out += ["Ta"] if st.lag else []
    else:
        out = [f"b{k}" for k in range(st.n_zeros + 1)] + [f"a{k}" for k in range(st.n_poles)]
    return tuple(out + ([DELAY_NAME] if st.delay else []))


def structure_units(st: Structure, gain_unit: str = "rad/s^2/V") -> dict[str, str]:
    """Unit of each parameter (``gain_unit`` is the unit of ``G``)."""
    out: dict[str, str] = {}
    for n in structure_names(st):
        if n == "K":
            out[n] = gain_unit
        elif n == "Ka":
            out[n] = "rad/V" if gain_unit == "rad/s^2/V" else f"{gain_unit} s^2"
        elif n[0] == "w":
            out[n] = "rad/s"
        elif n[0] == "z":
            out[n] = "1"
        elif n in ("Ta", DELAY_NAME):
            out[n] = "s"
        elif n[0] == "b":
            e = st.n_poles - int(n[1:])
            out[n] = gain_unit + (f" (rad/s)^{e}" if e else "")
        else:
            e = st.n_poles - int(n[1:])
            out[n] = f"(rad/s)^{e}"
    return out


def structure_form(st: Structure) -> str:
    """The structure in words (the ``form`` of model.json)."""
    if st.kind == "modes":
        g = "Ka s^2 / (s^2/w0^2 + 2 z0 s/w0 + 1)" if st.spring else "K"
        pairs = " ".join(f"(s^2/wz{i}^2 + 2 zz{i} s/wz{i} + 1)/(s^2/wp{i}^2 + 2 zp{i} s/wp{i} + 1)"
                         for i in range(1, st.n_modes + 1))
        out = " ".join(x for x in (g, pairs) if x)
        out += " / (Ta s + 1)" if st.lag else ""
    else:
        num = " + ".join(f"b{k} s^{k}" if k else "b0" for k in range(st.n_zeros, -1, -1))
        den = " + ".join([f"s^{st.n_poles}"] + [f"a{k} s^{k}" if k else "a0" for k in range(st.n_poles - 1, -1, -1)])
        out = f"({num}) / ({den})"
        out += " / s" if st.integrator else ""
    return out + (" exp(-s delay)" if st.delay else "")


def _quad(w: float, z: float) -> np.ndarray:
    return np.array([1.0 / w**2, 2.0 * z / w, 1.0])


def _n_rat(st: Structure) -> int:
    return st.n_params - (1 if st.delay else 0)


def _scaled_poly(c_desc_in_sprime: np.ndarray, w_ref: float) -> np.ndarray:
    """Coefficients (descending) in ``s`` of a polynomial given in ``s' = s / w_ref``."""
    n = c_desc_in_sprime.size - 1
    return c_desc_in_sprime * w_ref ** -np.arange(n, -1, -1, dtype=float)


def _rational_parts(st: Structure, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerator ``B(s')`` and monic denominator ``A(s')`` (descending powers of ``s' = s/w_ref``)."""
    nb = st.n_zeros + 1
    b = np.asarray(p[:nb], float)[::-1]
    a = np.concatenate([[1.0], np.asarray(p[nb:nb + st.n_poles], float)[::-1]])
    return b, a


def rational_from_params(st: Structure, p: np.ndarray) -> Rational:
    """The ``Rational`` (descending powers of s, without the dead time) of ``st`` at ``p``."""
    p = np.asarray(p, float)
    if st.kind == "modes":
        i = 0
        if st.spring:
            num, den = np.array([p[0], 0.0, 0.0]), _quad(p[1], p[2])
            i = 3
        else:
            num, den = np.array([p[0]]), np.array([1.0])
            i = 1
        for _ in range(st.n_modes):
            num = np.polymul(num, _quad(p[i], p[i + 1]))
            den = np.polymul(den, _quad(p[i + 2], p[i + 3]))
            i += 4
        if st.lag:
            den = np.polymul(den, [p[i], 1.0])
    else:
        b, a = _rational_parts(st, p)
        num, den = _scaled_poly(b, st.w_ref), _scaled_poly(a, st.w_ref)
    if st.integrator:
        den = np.polymul(den, [1.0, 0.0])
    return Rational(num, den)


def derivative_rationals(st: Structure, p: np.ndarray) -> list[Rational]:
    """``dG/dθ_i`` as rationals, one per parameter except the dead time (module docstring)."""
    p = np.asarray(p, float)
    G = rational_from_params(st, p)
    out: list[Rational] = []
    if st.kind == "modes":
        out.append(Rational(G.num / p[0], G.den) if p[0] != 0 else _gain_derivative(st, p))
        i = 1
        pairs: list[tuple[float, float, int]] = []        # (w, z, sign): +1 numerator, -1 denominator
        if st.spring:
            pairs.append((p[1], p[2], -1))
            i = 3
        for _ in range(st.n_modes):
            pairs += [(p[i], p[i + 1], 1), (p[i + 2], p[i + 3], -1)]
            i += 4
        for w, z, sgn in pairs:
            q = _quad(w, z)
            dq_dw = np.array([-2.0 / w**3, -2.0 * z / w**2, 0.0])
            dq_dz = np.array([0.0, 2.0 / w, 0.0])
            for dq in (dq_dw, dq_dz):
                out.append(Rational(sgn * np.polymul(G.num, dq), np.polymul(G.den, q)))
        if st.lag:
            Ta = max(float(p[i]), 1e-9)                  # the double pole at -1/Ta: see forms.TA_JACOBIAN_FLOOR_S
            out.append(Rational(-np.polymul(G.num, [1.0, 0.0]), np.polymul(G.den, [Ta, 1.0])))
    else:
        b, a = _rational_parts(st, p)
        A = _scaled_poly(a, st.w_ref)
        Bs = _scaled_poly(b, st.w_ref)
        extra = np.array([1.0, 0.0]) if st.integrator else np.array([1.0])
        for k in range(st.n_zeros + 1):
            e = np.zeros(k + 1)
            e[0] = st.w_ref ** -k                        # s'^k = s^k / w_ref^k
            out.append(Rational(e, np.polymul(A, extra)))
        for k in range(st.n_poles):
            e = np.zeros(k + 1)
            e[0] = st.w_ref ** -k
            out.append(Rational(-np.polymul(Bs, e), np.polymul(np.polymul(A, A), extra)))
    return out


def _gain_derivative(st: Structure, p: np.ndarray) -> Rational:
    q = p.copy()
    q[0] = 1.0
    return rational_from_params(st, q)


def _freq(g: Rational, w: np.ndarray, fs_hz: float | None) -> np.ndarray:
    return g.freqresp(w) if fs_hz is None else zoh_frequency_response(g, w, fs_hz)


def response(st: Structure, p: np.ndarray, w: np.ndarray, fs_hz: float | None = None) -> np.ndarray:
    """``G(j w)`` at ``w`` [rad/s] (through a zero-order hold at ``fs_hz`` [Hz] when given)."""
    G = _freq(rational_from_params(st, p), w, fs_hz)
    return G * np.exp(-1j * w * p[-1]) if st.delay else G


def jacobian(st: Structure, p: np.ndarray, w: np.ndarray, fs_hz: float | None = None,
             G: np.ndarray | None = None) -> np.ndarray:
    """``dG/dp`` at ``w`` [rad/s]: complex ``(len(w), n_params)`` (``G``: :func:`response` when known)."""
    ph = np.exp(-1j * w * p[-1]) if st.delay else 1.0
    cols = [_freq(d, w, fs_hz) * ph for d in derivative_rationals(st, p)]
    if st.delay:
        G = response(st, p, w, fs_hz) if G is None else G
        cols.append(-1j * w * G)
    return np.column_stack(cols)


def bounds(st: Structure, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box of the fit: frequencies and time constants positive, dampings in ``[1e-6, 50]``."""
    names = structure_names(st)
    lo = np.full(len(names), -np.inf)
    hi = np.full(len(names), np.inf)
    for i, n in enumerate(names):
        if n[0] == "w":
            lo[i] = 1e-9
        elif n[0] == "z":
            lo[i], hi[i] = 1e-6, 50.0
        elif n in ("Ta", DELAY_NAME):
            lo[i] = 0.0
    return lo, hi


def pair_from_quadratic(c2: float, c1: float) -> tuple[float, float]:
    """``(w, z)`` of ``c2 s^2 + c1 s + 1`` with ``c2, c1 > 0`` (``w = c2^{-1/2}``, ``z = c1 w / 2``)."""
    w = 1.0 / np.sqrt(c2)
    return float(w), float(c1 * w / 2)


def _pairs_of_roots(r: np.ndarray) -> list[tuple[float, float]]:
    """Split roots into unit-DC quadratics ``(w, z)``: complex pairs, then real roots two by two
    (reflected into the left half plane; a start only)."""
    r = np.asarray(r, complex)
    r = np.where(r.real > 0, -r.conj(), r)
    cpx = sorted([z for z in r if z.imag > 1e-9 * max(1.0, abs(z))], key=abs)
    real = sorted([z.real for z in r if abs(z.imag) <= 1e-9 * max(1.0, abs(z))], key=abs)
    out = [(float(abs(z)), float(max(-z.real / abs(z), 1e-3))) for z in cpx]
    for a, b in zip(real[0::2], real[1::2]):
        a, b = min(a, -1e-9), min(b, -1e-9)
        out.append(pair_from_quadratic(1.0 / (a * b), -(a + b) / (a * b)))
    return sorted(out)


def mode_frequencies(st: Structure, p: np.ndarray) -> dict[str, float]:
    """Anti-resonance and resonance frequencies [Hz] of a ``modes`` fit, by name."""
    names = structure_names(st)
    return {n: float(p[i] / (2 * np.pi)) for i, n in enumerate(names) if n[0] == "w"}


def start_points(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray,
                 sampling_hz: float | None = None) -> list[np.ndarray]:
    """Starts for the weighted fit: a Sanathanan–Koerner fit of the same orders factored into the
    structure's parameters, (``modes``) one from the peaks and dips of ``|H|``, and (``+spring``)
    those of a suspension below the band (:func:`_spring_below_band_starts`).

    ``rational`` gets :func:`rational_starts` (``sampling_hz`` [Hz]: the fit goes through a
    zero-order hold at that rate)."""
    if st.kind == "rational":
        return rational_starts(st, w, H, sd, sampling_hz)
    starts: list[np.ndarray] = []
    # modes: SK on the equivalent rational, then factored
    nz = 2 * st.n_modes + (2 if st.spring else 0)
    npo = 2 * st.n_modes + (2 if st.spring else 0) + (1 if st.lag else 0)
    num_pows = list(range(2 if st.spring else 0, nz + 1))
    cands = [_modes_from_sk(st, w, H, sd, num_pows, npo), _modes_from_peaks(st, w, H)]
    if st.spring:
        cands += _spring_below_band_starts(st, w, H, sd)
    for cand in cands:
        if cand is not None and np.all(np.isfinite(cand)):
            starts.append(np.concatenate([cand, [0.0]]) if st.delay else cand)
    return starts


#: Suspension frequencies a spring start tries below the band, as fractions of its lowest line, and
#: its damping. The lines above ``w0`` see ``Q0`` only through its tail ``(w0/w)^2``, so the start's
#: ``w0`` need not be close: on the motor bench (shared/data/real/fditools_twomass, type A) every
#: start of 1/16 to 1/2 with damping 0.1 or 0.5, and these three with 0.3, reached the same minimum
#: (chi2 equal to 1e-12) from both spring-free starts, as the start at type B's fit does.
SPRING_START_FRACTIONS = (1 / 8, 1 / 4, 1 / 2)
SPRING_START_DAMPING = 0.3


def _spring_below_band_starts(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray) -> list[np.ndarray]:
    """Spring starts for a suspension below the band: the spring-free structure's starts (its SK fit
    and its peaks), each with ``Q0`` at :data:`SPRING_START_FRACTIONS` of the lowest line ``w[0]``
    [rad/s] with damping :data:`SPRING_START_DAMPING`, and ``Ka = K / w0^2`` so that the spring
    factor's in-band limit ``Ka w0^2`` is the rigid-body gain ``K``.

    With ``w0`` below the band the lines see a rigid body with a small ``(w0/w)^2`` correction, so
    the other starts misplace the suspension: the SK fit spends its spring quadratic on the in-band
    resonance, and the largest peak of ``|H|/w^2`` is that resonance too; the fit then gives the
    anti-resonance a frequency the lines cannot pin ("wz1 not identifiable")."""
    plain = replace(st, spring=False, delay=False)
    nz, npo = 2 * st.n_modes, 2 * st.n_modes + (1 if st.lag else 0)
    out: list[np.ndarray] = []
    for q in (_modes_from_sk(plain, w, H, sd, list(range(nz + 1)), npo), _modes_from_peaks(plain, w, H)):
        if q is None or not np.all(np.isfinite(q)):
            continue
        for frac in SPRING_START_FRACTIONS:
            w0 = frac * float(w[0])
            out.append(np.concatenate([[q[0] / w0**2, w0, SPRING_START_DAMPING], q[1:]]))
    return out


#: Dead times a ``rational:...+delay`` start tries, as fractions of ``1 / f_max`` (the band's top
#: line): a step of 1/16 leaves at most pi/16 rad of phase at the top line for the fit to refine.
DELAY_START_FRACTIONS = tuple(k / 16 for k in range(17))


def rational_starts(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray,
                    sampling_hz: float | None = None) -> list[np.ndarray]:
    """Starts of a ``rational`` fit (internal vector, ``s' = s / st.w_ref``), from linear
    Sanathanan–Koerner fits of the same orders.

    The linear fit sees a plain rational, so what the weighted fit adds around it is taken out of
    the lines first: through a zero-order hold at ``sampling_hz`` [Hz], the lines are divided by
    the hold's kernel ``(1 - e^{-j w T})/(j w T)`` (the hold's phase, up to ``w T / 2`` rad, is
    otherwise fitted by misplaced poles and zeros: a local minimum, often unstable). Two starts:
    the linear fit of those lines, and that of the lines with the dead time of
    :data:`DELAY_START_FRACTIONS` whose linear fit leaves the smallest weighted residual divided
    out (with ``+delay`` that dead time starts the fit's; without, the delay-free rational is a
    better start for the fit that approximates the delay by its poles and zeros than the linear
    fit bent to it). The weighted fit keeps the one of least chi2.

    Parameters
    ----------
    st : Structure
        A ``rational`` structure with its ``w_ref`` [rad/s].
    w : ndarray
        Lines [rad/s].
    H, sd : ndarray
        Response and its standard deviation per line.
    sampling_hz : float, optional
        The fit's hold rate [Hz].

    Returns
    -------
    list of ndarray
        One or two starts (one when every linear fit fails), each of ``st.n_params`` values (the dead time [s] last with ``+delay``).
    """
    Hn = H * 1j * w if st.integrator else H
    sdn = sd * w if st.integrator else sd
    if sampling_hz:
        Z = hold_kernel(w, float(sampling_hz))
        Hn, sdn = Hn / Z, sdn / np.abs(Z)
    starts: list[np.ndarray] = []
    for tau in sorted({0.0, _delay_start(st, w, Hn, sdn)}):
        q = _sk_rational(st, w, Hn * np.exp(1j * w * tau), sdn)
        if q is not None:
            starts.append(np.concatenate([q, [tau]]) if st.delay else q)
    if not starts:
        q = np.concatenate([np.zeros(st.n_zeros), [np.median(np.abs(Hn))],
                            np.real(np.poly(-np.ones(st.n_poles)))[::-1][:-1]])
        starts.append(np.concatenate([q, [0.0]]) if st.delay else q)
    return starts


def _sk_rational(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray) -> np.ndarray | None:
    """The SK fit of ``st``'s orders to ``H`` (``s' = s / st.w_ref``) as the internal vector, its
    poles reflected into the left half-plane (a stable start); None when it fails."""
    try:
        b, a = sk_fit(w / st.w_ref, H, sd, list(range(st.n_zeros + 1)), list(range(1, st.n_poles + 1)))
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))) or a[-1] == 0:
        return None
    # D = 1 + sum a_j s'^j -> monic: divide by the leading coefficient
    den = np.concatenate([[1.0], a]) / a[-1]                      # ascending, den[-1] = 1
    roots = np.roots(den[::-1])
    roots = np.where(roots.real > 0, -roots.conj(), roots)
    mon = np.real(np.poly(roots))[::-1]                           # ascending, monic
    return np.concatenate([b / a[-1], mon[:-1]])


def _delay_start(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray) -> float:
    """The dead time [s] among :data:`DELAY_START_FRACTIONS` ``/ f_max`` whose SK fit of ``H e^{j w tau}``
    leaves the smallest weighted residual (0 when none is finite)."""
    plain = replace(st, delay=False)
    best = (np.inf, 0.0)
    for tau in np.asarray(DELAY_START_FRACTIONS) * (2 * np.pi / w[-1]):
        Ht = H * np.exp(1j * w * tau)
        q = _sk_rational(plain, w, Ht, sd)
        if q is None:
            continue
        with np.errstate(all="ignore"):
            cost = float(np.sum(np.abs(response(plain, q, w) - Ht) ** 2 / sd**2))
        if np.isfinite(cost) and cost < best[0]:
            best = (cost, float(tau))
    return best[1]


def _modes_from_sk(st: Structure, w: np.ndarray, H: np.ndarray, sd: np.ndarray, num_pows: list[int],
                   npo: int) -> np.ndarray | None:
    try:
        wr = float(np.sqrt(w[0] * w[-1]))
        b, a = sk_fit(w / wr, H, sd, num_pows, list(range(1, npo + 1)))
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
        return None
    bn = np.zeros(max(num_pows) + 1)
    bn[num_pows] = b
    bn = bn * wr ** -np.arange(bn.size)                    # ascending in s
    an = np.concatenate([[1.0], a]) * wr ** -np.arange(npo + 1)
    zr = np.roots(bn[::-1][: bn.size - (2 if st.spring else 0)]) if bn.size > (3 if st.spring else 1) else np.array([])
    pr = np.roots(an[::-1])
    pr = np.where(pr.real > 0, -pr.conj(), pr)
    p: list[float] = []
    lag_T = None
    if st.lag:
        real = [z for z in pr if abs(z.imag) <= 1e-9 * max(1.0, abs(z))]
        if not real:
            return None
        far = max(real, key=lambda z: abs(z))
        lag_T = float(1.0 / max(abs(far.real), 1e-12))
        k = int(np.argmin(np.abs(pr - far)))
        pr = np.delete(pr, k)
    zp = _pairs_of_roots(zr)
    pp = _pairs_of_roots(pr)
    if len(zp) != st.n_modes or len(pp) != st.n_modes + (1 if st.spring else 0):
        return None
    gain = bn[2] if st.spring else bn[0]                    # low-frequency coefficient
    p.append(float(gain))
    if st.spring:
        p += list(pp[0])
        pp = pp[1:]
    for (wz, zz), (wp, zp_) in zip(zp, pp):
        p += [wz, zz, wp, zp_]
    if st.lag:
        p.append(lag_T)
    return np.array(p, float)


def _modes_from_peaks(st: Structure, w: np.ndarray, H: np.ndarray) -> np.ndarray | None:
    """Resonances at the largest local maxima of ``|H|`` (after removing the low-frequency slope of
    the spring form), anti-resonances at the deepest minimum below each; dampings 0.05."""
    mag = np.abs(H) / (w**2 if st.spring else 1.0)
    if mag.size < 5:
        return None
    lm = np.log(mag)
    peaks = [k for k in range(1, mag.size - 1) if lm[k] >= lm[k - 1] and lm[k] >= lm[k + 1]]
    peaks = sorted(sorted(peaks, key=lambda k: -lm[k])[: st.n_modes + (1 if st.spring else 0)])
    if len(peaks) < st.n_modes + (1 if st.spring else 0):
        return None
    p: list[float] = []
    if st.spring:
        k0 = peaks[0]
        p += [float(np.abs(H[0]) / w[0] ** 2), float(w[k0]), 0.05]
        peaks = peaks[1:]
    else:
        p.append(float(np.abs(H[0]) * np.sign(np.real(H[0]) or 1.0)))
    prev = 0
    for k in peaks:
        lo = prev if prev < k else 0
        j = lo + int(np.argmin(lm[lo:k])) if k > lo else max(k - 1, 0)
        p += [float(w[j]), 0.05, float(w[k]), 0.05]
        prev = k
    if st.lag:
        p.append(float(1.0 / (2 * w[-1])))
    return np.array(p, float)
