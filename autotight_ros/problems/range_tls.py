"""Truncated-least-squares range-only localization, lifted with inlier indicators (paper 000 VI-D).

State: position ``x`` (3) and one indicator ``theta_k in {-1, 1}`` per range (1: inlier). Cost
(paper 000 eq 36 with the range residual of eq 26, ``e_k = d_k^2 - |m_k - x|^2``)::

    f = sum_k (1 + theta_k)/2 w_k e_k^2 + (1 - theta_k)/2 cbar^2

Lifted vector (blocks): ``h``, ``x`` (3), ``z = |x|^2`` (1, eq 27), and per range ``u_k =
theta_k [h, x, z]`` (5: ``theta_k``, ``theta_k x``, ``theta_k z``), so ``theta_k e_k^2 =
e_k([h, x, z]) e_k(u_k)`` is quadratic in the lifted vector. Primary constraints: the substitution
``h z - |x|^2 = 0`` and ``theta_k^2 = h^2``; every other relation (``u_k u_k^T = x x^T``,
``theta_k x = h theta_k x``, ...) is left to AutoTight / AutoTemplate to find
(``learning/specs.py``, problem ``range-tls``). Size ``5 + 5 N``; the templates learned on a small
N apply to any N by renaming ``u_k`` (paper 000 V-C).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from autotight_ros.linalg.sym_sparse import sym_csr
from autotight_ros.problems.base import Lifter
from autotight_ros.types import InvalidMeasurement, RangeMeasurements

#: truncation cbar^2 of the learning example (chi2(1) 0.99 quantile)
DEFAULT_CBAR2 = 6.6348966010212145


def tls_weights(meas: RangeMeasurements) -> np.ndarray:
    """w_k of eq 26 from the range sigmas (1 / (4 sigma^2 (d^2 + sigma^2))), ones without."""
    r = np.asarray(meas.ranges, float)
    if meas.sigmas is None:
        return np.ones_like(r)
    v = np.asarray(meas.sigmas, float) ** 2
    return 1.0 / (4.0 * v * (r * r + v))


class RangeTLSLifter(Lifter):
    """TLS range-only lifter for one position and ``n_anchors`` ranges (module docstring)."""

    name = "range_tls"

    def __init__(self, n_anchors: int = 4, box: float = 1.0, cbar2: float = DEFAULT_CBAR2):
        if n_anchors < 1:
            raise ValueError("need n_anchors >= 1")
        if not cbar2 > 0:
            raise ValueError("cbar2 must be > 0")
        self.n_anchors, self.box, self.cbar2 = int(n_anchors), float(box), float(cbar2)
        dims = {"h": 1, "x": 3, "z": 1}
        for k in range(self.n_anchors):
            dims[f"u_{k}"] = 5
        super().__init__(dims)

    # ------------------------------------------------------------------ lifting
    def lift(self, theta) -> np.ndarray:
        """theta = [x (3), theta_1 .. theta_N] -> [h, x, z, theta_k [1, x, z] ...]."""
        th = np.asarray(theta, dtype=float).reshape(-1)
        p, s = th[:3], th[3 : 3 + self.n_anchors]
        base = np.concatenate([[1.0], p, [p @ p]])
        return np.concatenate([base] + [sk * base for sk in s])

    def sample_theta(self, rng: np.random.Generator) -> np.ndarray:
        return np.concatenate(
            [rng.uniform(0.0, self.box, 3), rng.choice([-1.0, 1.0], size=self.n_anchors)]
        )

    def theta_from_x(self, x) -> np.ndarray:
        x = self.normalise_h(x)
        sl = self.var_slices()
        return np.concatenate(
            [x[sl["x"]], [np.sign(x[sl[f"u_{k}"].start]) or 1.0 for k in range(self.n_anchors)]]
        )

    def get_A_primary(self) -> list[sp.csr_matrix]:
        """h z - |x|^2 = 0 (eq 27) and theta_k^2 - h^2 = 0 (theta_k in {-1, 1})."""
        sl, h = self.var_slices(), self.h_index
        xs, zs = sl["x"].start, sl["z"].start
        e = {(h, zs): 1.0}
        for i in range(3):
            e[(xs + i, xs + i)] = -1.0
        out = [sym_csr(e, self.dim)]
        for k in range(self.n_anchors):
            t = sl[f"u_{k}"].start
            out.append(sym_csr({(t, t): 1.0, (h, h): -1.0}, self.dim))
        return out

    def get_B_domain(self, radius: float | None = None) -> list[sp.csr_matrix]:
        """Domain |x| <= R (paper 000 VI-D: the Archimedean condition of [7]) as inequalities
        ``x^T B x <= 0``: ``h z - R^2 h^2`` and its products with ``h +- theta_k`` (both factors
        are >= 0 on the domain). Default R: the diagonal of the box, twice."""
        R2 = float(radius) ** 2 if radius is not None else 12.0 * self.box**2
        sl, h = self.var_slices(), self.h_index
        zs = sl["z"].start
        out = [sym_csr({(h, zs): 1.0, (h, h): -R2}, self.dim)]
        for k in range(self.n_anchors):
            t = sl[f"u_{k}"].start  # theta_k; theta_k z sits at u_k's last entry
            tz = sl[f"u_{k}"].stop - 1
            for sign in (1.0, -1.0):
                e = {(h, zs): 1.0, (h, h): -R2, (h, tz): sign, (h, t): -sign * R2}
                out.append(sym_csr(e, self.dim))
        return out

    # ------------------------------------------------------------------ cost
    def get_Q(self, meas: RangeMeasurements) -> np.ndarray:
        """Q with x^T Q x = f of the module docstring (weights from ``meas.sigmas``)."""
        a = np.asarray(meas.anchors, float)
        r = np.asarray(meas.ranges, float)
        if a.shape != (self.n_anchors, 3) or r.shape != (self.n_anchors,):
            raise InvalidMeasurement(f"need {self.n_anchors} anchors and ranges, got {a.shape}")
        w = tls_weights(meas)
        sl, h = self.var_slices(), self.h_index
        Q = np.zeros((self.dim, self.dim))
        base = np.r_[h, np.arange(sl["x"].start, sl["z"].stop)]
        for k in range(self.n_anchors):
            row = np.concatenate([[r[k] ** 2 - a[k] @ a[k]], 2.0 * a[k], [-1.0]])
            M = np.outer(row, row) * w[k]
            u = np.arange(sl[f"u_{k}"].start, sl[f"u_{k}"].stop)
            Q[np.ix_(base, base)] += 0.5 * M
            Q[np.ix_(base, u)] += 0.25 * M
            Q[np.ix_(u, base)] += 0.25 * M
            Q[h, h] += 0.5 * self.cbar2
            Q[h, u[0]] -= 0.25 * self.cbar2
            Q[u[0], h] -= 0.25 * self.cbar2
        return Q

    def cost(self, meas: RangeMeasurements, theta) -> float:
        """f evaluated directly (no lifting)."""
        th = np.asarray(theta, float).reshape(-1)
        p, s = th[:3], th[3:]
        e = np.asarray(meas.ranges, float) ** 2 - np.sum((np.asarray(meas.anchors) - p) ** 2, 1)
        w = tls_weights(meas)
        return float(np.sum(0.5 * (1 + s) * w * e * e + 0.5 * (1 - s) * self.cbar2))

    # ------------------------------------------------------------------ simulation
    def simulate(
        self,
        rng: np.random.Generator,
        noise: float = 0.01,
        outlier_fraction: float = 0.25,
        nlos: float = 0.5,
        **kw,
    ):
        """Anchors and position in [0, box]^3, ranges |m_k - x| + N(0, noise^2); a fraction
        ``outlier_fraction`` of them NLOS-like: + U(nlos, 3 nlos) box-relative (always longer).
        Returns (theta_gt with the true indicators, RangeMeasurements)."""
        n = self.n_anchors
        anchors = rng.uniform(0.0, self.box, size=(n, 3))
        p = rng.uniform(0.0, self.box, 3)
        r = np.linalg.norm(anchors - p, axis=1) + noise * rng.normal(size=n)
        n_out = round(outlier_fraction * n)
        s = np.ones(n)
        bad = rng.choice(n, size=n_out, replace=False)
        r[bad] += rng.uniform(nlos, 3 * nlos, n_out) * self.box
        s[bad] = -1.0
        meas = RangeMeasurements(
            anchors=anchors,
            ranges=np.maximum(r, 0.0),
            sigmas=np.full(n, max(noise, 1e-6)),
            ids=np.arange(n),
        )
        return np.concatenate([p, s]), meas


def tls_local_solve(lifter: RangeTLSLifter, meas: RangeMeasurements, init) -> np.ndarray:
    """Local TLS solution: alternate a weighted range fit on the current inliers and indicators
    theta_k = sign(cbar^2 - w_k e_k^2), from ``init`` (position (3) or full theta)."""
    from scipy.optimize import least_squares

    th = np.asarray(init, float).reshape(-1)
    p = th[:3].copy()
    a, r = np.asarray(meas.anchors, float), np.asarray(meas.ranges, float)
    w = tls_weights(meas)
    s = np.ones(len(r)) if len(th) < 3 + len(r) else th[3:].copy()
    for _ in range(10):
        inl = s > 0
        if inl.sum() >= 3:
            sw = np.sqrt(w[inl])

            def res(q, sw=sw, ai=a[inl], ri=r[inl]):
                return sw * (ri**2 - np.sum((ai - q) ** 2, 1))

            p = least_squares(res, p, xtol=1e-14, ftol=1e-14, gtol=1e-14).x
        e = r**2 - np.sum((a - p) ** 2, 1)
        s_new = np.where(w * e * e <= lifter.cbar2, 1.0, -1.0)
        if np.array_equal(s_new, s):
            break
        s = s_new
    return np.concatenate([p, s])
