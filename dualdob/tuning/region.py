r"""The model's confidence region: the plants of ``Ga~``'s parameter covariance the constraints hold on.

``dualdob identify`` writes the covariance ``C`` of the fitted parameters ``p`` of ``Ga~``
(model.json ``Ga.covariance``, linear in the physical parameters and their units, e.g. ``Ka``
[rad/s^2/V], ``wn`` [rad/s], ``xi`` [1], ``Ta`` [s]; the asymptotic covariance of the weighted
ML fit). Its confidence region at level ``q`` is the ellipsoid

.. math::

    (p - \hat p)^T C^{-1} (p - \hat p) \le r^2, \qquad r^2 = \chi^2_{k}(q),

with ``k`` the number of parameters in ``C`` (``r = 3.08`` for ``k = 4``, ``q = 0.95``).

Choice: sampled vertices, not a linearised worst case. The tuner imposes its rows on
``2 k`` plants at ``+-r`` along the principal axes of the correlation matrix (scale-free: the
parameters' units differ by 16 orders of magnitude), and on :data:`N_RANDOM` further points
drawn uniformly on the ellipsoid's surface (seed :data:`SEED`; none by default). A row that is
linear in ``p`` over the region is then held at its worst case up to the factor
``max_i |a.e_i| / ||a||_C >= 1/sqrt(k)``: for ``k = 4`` at least at ``r/2 = 1.54`` standard
deviations in the worst direction, i.e. on at least 93.8 % of the plants drawn from ``C``.
docs/tuning.md measures the share on 200 drawn plants, and what surface points add and cost. The vertices enter the
existing machinery as plants (:class:`dualdob.loops.algebra.Grid` with the plant's response
in place of ``Ga``), so every row, its gradient and its cone form come from the same kernel.
A linearised worst case would need the rows' derivatives in ``p`` as well, a second chain
rule for every row kind.

Each plant is rebuilt from its parameter vector by the structure's own parameter map (the
paper's form by :func:`dualdob.gaform.ga_rational`, ``modes:N`` and ``rational:NP/NZ`` by
:func:`dualdob.sysid.structures.rational_from_params`), and enters the loop as the nominal
grid's ``Ga`` times ``G(p)/G(p_hat)`` (the hold delay and a fitted dead time's change kept).
``Gp~`` is an observer model, not a plant: the true velocity loop of the loop algebra is
``Ga`` closed by ``Ca``, ``Cv``, so ``Gp``'s covariance moves no plant and is not used.

Examples
--------
>>> import numpy as np
>>> from dualdob.modelfile import FittedModel, Param
>>> from dualdob.gaform import ga_rational
>>> P = {"Ka": Param(2e-3, "rad/s^2/V"), "wn": Param(41.5, "rad/s"), "xi": Param(0.35, "1"), "Ta": Param(3.5e-4, "s")}
>>> fm = FittedModel("paper", P, ga_rational(2e-3, 41.5, 0.35, 3.5e-4), covariance=np.diag([1e-10, 0.04, 1e-4, 1e-12]),
...                  covariance_params=("Ka", "wn", "xi", "Ta"), quality={"ga_form": "paper"})
>>> reg = confidence_region(fm)
>>> reg.n_plants, round(reg.radius, 3)
(8, 3.08)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.special import chdtri

from dualdob.gaform import ga_rational
from dualdob.loops.algebra import Grid, LoopBlocks
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel
from dualdob.sysid.errors import IdentificationError
from dualdob.sysid.structures import DELAY_NAME, parse_structure, rational_from_params, structure_names

__all__ = ["ConfidenceRegion", "confidence_region", "region_grid", "region_grids", "LEVEL", "N_RANDOM", "SEED", "REBUILD_RTOL"]

#: Confidence level of the region.
LEVEL = 0.95
#: Random points on the ellipsoid's surface beside the ``2 k`` axis vertices.
N_RANDOM = 0
#: Seed of those points (and the default seed of :meth:`ConfidenceRegion.draws`).
SEED = 0
#: The structure's parameter map must reproduce model.json's num/den to this relative error at
#: the fitted point (both come from the same floats: 1e-9 is six orders over rounding).
REBUILD_RTOL = 1e-9
#: Eigenvalues of the correlation matrix below this (relative to the largest) span no direction.
_RANK_RTOL = 1e-12


@dataclass(frozen=True)
class ConfidenceRegion:
    """The ``LEVEL`` confidence ellipsoid of ``Ga~``'s parameters and the plants sampled on it.

    Attributes
    ----------
    names : tuple of str
        The structure's parameters, in the order of ``p0`` (those of the covariance and the fixed ones).
    p0 : ndarray
        The fitted values (model.json ``Ga.params``), in their units.
    free : ndarray of int
        Indices into ``p0`` of the covariance's parameters.
    cov : ndarray
        Covariance of ``p0[free]``.
    level, radius : float
        Confidence level and ``r = sqrt(chi2_k^-1(level))``.
    structure : str
        ``"paper"`` or the structure spec (``modes:1+lag``, ``rational:4/2``...).
    vertices : ndarray, shape (m, len(p0))
        The plants the rows are imposed on (stable ones only).
    kinds : tuple of str
        ``"+axis i"``, ``"-axis i"`` or ``"surface"``, one per vertex.
    dropped : int
        Vertices left out because their ``Ga`` is unstable (a region reaching beyond physical plants).
    """

    names: tuple[str, ...]
    p0: np.ndarray
    free: np.ndarray
    cov: np.ndarray
    level: float
    radius: float
    structure: str
    vertices: np.ndarray
    kinds: tuple[str, ...]
    dropped: int
    rebuild: Callable[[np.ndarray], Rational]

    @property
    def n_plants(self) -> int:
        return int(len(self.vertices))

    def _delay(self, p: np.ndarray) -> float:
        return float(p[self.names.index(DELAY_NAME)]) if DELAY_NAME in self.names else 0.0

    def response_ratio(self, P: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``G(p) e^{-s d(p)} / (G(p0) e^{-s d(p0)})`` at ``s`` for each row of ``P`` (shape ``(m, K)``)."""
        G0 = self.rebuild(self.p0)(s)
        d0 = self._delay(self.p0)
        out = np.empty((len(P), len(s)), complex)
        for i, p in enumerate(np.atleast_2d(P)):
            out[i] = self.rebuild(p)(s) / G0 * np.exp(-s * (self._delay(p) - d0))
        return out

    def stable(self, p: np.ndarray) -> bool:
        """Whether the plant at ``p`` is stable (every pole in the open left half-plane; a pole at 0 allowed)."""
        poles = self.rebuild(p).poles()
        return bool(np.all((poles.real < 0) | (np.abs(poles) < 1e-9)))

    def draws(self, n: int, seed: int = SEED) -> np.ndarray:
        """``n`` parameter vectors drawn from ``N(p0, C)`` (seeded), shape ``(n, len(p0))``."""
        rng = np.random.default_rng(seed)
        P = np.tile(self.p0, (n, 1))
        L = _factor(self.cov)
        P[:, self.free] += rng.standard_normal((n, L.shape[1])) @ L.T
        return P

    def to_dict(self) -> dict[str, Any]:
        """What design.json records of the region (``robust_set``)."""
        sd = np.sqrt(np.diag(self.cov))
        return {"kind": "confidence region", "level": self.level, "radius": self.radius, "structure": self.structure,
                "params": [self.names[i] for i in self.free],
                "sd": [float(v) for v in sd], "n_plants": self.n_plants, "n_axis": sum(k != "surface" for k in self.kinds),
                "n_surface": sum(k == "surface" for k in self.kinds), "seed": SEED, "dropped_unstable": self.dropped,
                "rows": "every performance and margin row (small gain at small_gain_margin, as in inputs.options)"}

    def describe(self) -> str:
        """One line for the command's output."""
        sd = np.sqrt(np.diag(self.cov))
        rel = ", ".join(f"{self.names[i]} +-{100 * self.radius * s / abs(self.p0[i]):.2g} %"
                        for i, s in zip(self.free, sd) if self.p0[i] != 0)
        drop = f", {self.dropped} unstable vertices left out" if self.dropped else ""
        return (f"robust set: the {100 * self.level:g} % confidence region of Ga~ from the model's covariance "
                f"({rel} at its extremes; {self.n_plants} plants{drop}), every row imposed on each")


def _factor(cov: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = cov`` (columns: the scaled principal axes of the correlation matrix)."""
    d = np.diag(cov)
    sd = np.where(d > 0, np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
    safe = np.where(sd > 0, sd, 1.0)
    lam, V = np.linalg.eigh(cov / np.outer(safe, safe))
    keep = lam > _RANK_RTOL * max(float(lam.max()), 0.0)
    return sd[:, None] * V[:, keep] * np.sqrt(lam[keep])


def _rebuilder(fm: FittedModel) -> tuple[tuple[str, ...], str, Callable[[np.ndarray], Rational]] | None:
    """The structure's parameter names, its spec and its map ``p -> Ga`` (None: not a known structure)."""
    spec = str(fm.quality.get("ga_form", "") or "")
    if spec in ("", "paper") and all(k in fm.params for k in ("Ka", "wn", "xi")):
        names = ("Ka", "wn", "xi", "Ta")

        def paper(p: np.ndarray) -> Rational:
            return ga_rational(float(p[0]), float(p[1]), float(p[2]), float(p[3]))
        return names, "paper", paper
    try:
        st = parse_structure(spec)
    except IdentificationError:
        return None
    # model.json holds the physical coefficients (w_ref folded in): the map at w_ref = 1
    return structure_names(st), st.spec, lambda p: rational_from_params(st, p)


def confidence_region(fm: FittedModel, *, level: float = LEVEL, n_random: int = N_RANDOM,
                      seed: int = SEED) -> ConfidenceRegion | None:
    """The confidence region of the fitted ``Ga~`` ``fm``, or None when it has no usable covariance.

    None: no covariance (a hand-written model), a covariance of zero rank, or a form whose
    parameter map is unknown or does not reproduce the file's num/den (the tuner then uses the
    fixed box and says so).

    Parameters
    ----------
    fm : FittedModel
        model.json's ``Ga`` (its covariance validated by :func:`dualdob.modelfile.load_model`).
    level : float
        Confidence level of the ellipsoid.
    n_random : int
        Surface points beside the axis vertices.
    seed : int
        Seed of the surface points.
    """
    if fm.covariance is None or not fm.covariance_params:
        return None
    rb = _rebuilder(fm)
    if rb is None:
        return None
    names, spec, rebuild = rb
    if any(n not in names for n in fm.covariance_params):
        return None
    p0 = np.array([fm.params[n].value if n in fm.params else (fm.delay_s if n == DELAY_NAME else 0.0)
                   for n in names], float)
    w = 2 * np.pi * np.logspace(-1, 3, 9)
    G, Gf = rebuild(p0)(1j * w), fm.tf(1j * w)
    if not np.all(np.abs(G - Gf) <= REBUILD_RTOL * np.abs(Gf)):
        return None
    free = np.array([names.index(n) for n in fm.covariance_params], int)
    cov = np.asarray(fm.covariance, float)
    L = _factor(cov)
    k = L.shape[1]
    if k == 0:
        return None
    r = float(np.sqrt(chdtri(k, 1.0 - level)))
    dirs, kinds = [], []
    for i in range(k):
        for sgn in (1, -1):
            dirs.append(sgn * L[:, i])
            kinds.append(f"{'+' if sgn > 0 else '-'}axis {i + 1}")
    z = np.random.default_rng(seed).standard_normal((n_random, k))
    for u in z / np.linalg.norm(z, axis=1, keepdims=True):
        dirs.append(L @ u)
        kinds.append("surface")
    reg = ConfidenceRegion(tuple(names), p0, free, cov, float(level), r, spec, np.zeros((0, len(p0))), (), 0, rebuild)
    V, K = [], []
    for d, kd in zip(dirs, kinds):
        p = p0.copy()
        p[free] += r * d
        if reg.stable(p):
            V.append(p)
            K.append(kd)
    return ConfidenceRegion(tuple(names), p0, free, cov, float(level), r, spec,
                            np.array(V).reshape(len(V), len(p0)), tuple(K), len(dirs) - len(V), rebuild)


def region_grid(blocks: LoopBlocks, region: ConfidenceRegion, w: np.ndarray, P: np.ndarray | None = None) -> Grid:
    """The plants of ``region`` (its vertices, or the parameter vectors ``P``) at ``w`` [rad/s] on one
    :class:`Grid`, plant after plant (``len(P) * len(w)`` points): the nominal blocks with ``Ga`` (and
    its hold delay) times the plant's :meth:`~ConfidenceRegion.response_ratio`."""
    w = np.asarray(w, float)
    G0 = Grid.build(blocks, w)
    return G0.with_plants(G0.Ga[None, :] * region.response_ratio(region.vertices if P is None else P, 1j * w))


def region_grids(blocks: LoopBlocks, region: ConfidenceRegion, w: np.ndarray, P: np.ndarray | None = None) -> list[Grid]:
    """:func:`region_grid` as one :class:`Grid` per plant."""
    G = region_grid(blocks, region, w, P)
    K = len(np.atleast_1d(w))
    return [G.take(slice(i, i + K)) for i in range(0, len(G.w), K)]
