"""Range-only localization (paper 000 eq 26-28), one or more independent positions.

Cost (eq 26): ``sum_k (d_k^2 - |m_k - theta|^2)^2 = sum_k (d_k^2 - |m_k|^2 + 2 m_k^T theta -
|theta|^2)^2``, quadratic in the lifted vector once ``|theta|^2`` is a variable:

- ``lifting="z"`` (eq 27): ``z_n = |theta_n|^2`` (size 1);
- ``lifting="y"`` (eq 28): ``y_n = vech(theta_n theta_n^T)`` (size d(d+1)/2) with the sqrt(2)
  off-diagonal convention of :mod:`autotight_ros.linalg.svec` (paper 000 divides the diagonal by
  sqrt(2) instead; the two differ by a constant factor, the constraint null spaces are equal).
  ``|theta|^2`` is then the sum of the diagonal entries of ``y``.

Blocks: ``h, x_0, z_0, x_1, z_1, ...`` (``y_n`` instead of ``z_n``). Primary constraints are the
substitution constraints only. theta is an ``(n_positions, d)`` array.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from autotight_ros.linalg.svec import SQRT2, vech, vech_indices, vech_size
from autotight_ros.linalg.sym_sparse import sym_csr
from autotight_ros.problems.base import CostRoundoff, Lifter, gamma
from autotight_ros.types import InvalidMeasurement, RangeMeasurements

LIFTINGS = ("z", "y")


def range_cost(meas: RangeMeasurements, position, weights=None) -> float:
    """Eq 26 evaluated directly for one position: sum_k w_k (d_k^2 - |m_k - theta|^2)^2."""
    r = meas.ranges**2 - np.sum((meas.anchors - np.asarray(position, dtype=float)) ** 2, axis=1)
    w = np.ones_like(r) if weights is None else np.asarray(weights, dtype=float)
    return float(np.sum(w * r**2))


def validate_ranges(meas: RangeMeasurements, d: int = 3) -> None:
    """Raise InvalidMeasurement unless anchors (N,d) and ranges (N,) are finite and ranges >= 0."""
    a = np.asarray(meas.anchors, dtype=float)
    r = np.asarray(meas.ranges, dtype=float)
    if a.ndim != 2 or a.shape[1] != d or r.shape != (len(a),):
        raise InvalidMeasurement(
            f"range data needs anchors (N,{d}) and ranges (N,); got {a.shape}, {r.shape}"
        )
    if len(r) == 0:
        raise InvalidMeasurement("no range measurements")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(r))):
        raise InvalidMeasurement("range data contains non-finite values")
    if np.any(r < 0):
        raise InvalidMeasurement("negative range")


class RangeOnlyLifter(Lifter):
    """Lifter for range-only localization of ``n_positions`` positions in R^d."""

    name = "range_only"

    def __init__(self, n_positions: int = 1, lifting: str = "z", d: int = 3, box: float = 10.0):
        if lifting not in LIFTINGS:
            raise ValueError(f"lifting must be one of {LIFTINGS}, got {lifting!r}")
        if n_positions < 1 or d < 1:
            raise ValueError("need n_positions >= 1 and d >= 1")
        self.n_positions, self.lifting, self.d, self.box = (
            int(n_positions),
            lifting,
            int(d),
            float(box),
        )
        self.sub_size = 1 if lifting == "z" else vech_size(self.d)
        dims = {"h": 1}
        for n in range(self.n_positions):
            dims[f"x_{n}"] = self.d
            dims[f"{lifting}_{n}"] = self.sub_size
        super().__init__(dims)
        self.name = f"range_only_{lifting}"

    # ------------------------------------------------------------------ lifting
    def substitution(self, position) -> np.ndarray:
        """z = |theta|^2 (eq 27) or y = vech(theta theta^T) (eq 28) of one position."""
        p = np.asarray(position, dtype=float).reshape(self.d)
        return np.array([p @ p]) if self.lifting == "z" else vech(np.outer(p, p))

    def lift(self, theta) -> np.ndarray:
        th = np.asarray(theta, dtype=float).reshape(self.n_positions, self.d)
        parts = [np.ones(1)]
        for p in th:
            parts += [p, self.substitution(p)]
        return np.concatenate(parts)

    def sample_theta(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(0.0, self.box, size=(self.n_positions, self.d))

    def theta_from_x(self, x) -> np.ndarray:
        x = self.normalise_h(x)
        sl = self.var_slices()
        return np.stack([x[sl[f"x_{n}"]] for n in range(self.n_positions)])

    # ------------------------------------------------------------------ constraints
    def _norm_sq_coeffs(self) -> np.ndarray:
        """Coefficients c with |theta|^2 = c . sub (sub = z or y)."""
        if self.lifting == "z":
            return np.ones(1)
        rows, cols = vech_indices(self.d)
        return (rows == cols).astype(float)

    def get_A_primary(self) -> list[sp.csr_matrix]:
        """Substitution constraints: h z_n - |x_n|^2 = 0, or h y_n[k] - s_k x_n[i] x_n[j] = 0
        with s_k = 1 on the diagonal and sqrt(2) off it (eq 27 / eq 28)."""
        sl, h, out = self.var_slices(), self.h_index, []
        for n in range(self.n_positions):
            xs, ss = sl[f"x_{n}"].start, sl[f"{self.lifting}_{n}"].start
            if self.lifting == "z":
                e = {(h, ss): 1.0}
                for i in range(self.d):
                    e[(xs + i, xs + i)] = -1.0
                out.append(sym_csr(e, self.dim))
                continue
            for k, (i, j) in enumerate(zip(*vech_indices(self.d))):
                e = {(h, ss + k): 1.0, (xs + i, xs + j): -(1.0 if i == j else SQRT2)}
                out.append(sym_csr(e, self.dim))
        return out

    # ------------------------------------------------------------------ cost
    def residual_rows(self, meas: RangeMeasurements, n: int = 0) -> np.ndarray:
        """Rows a_k with a_k . x = d_k^2 - |m_k|^2 + 2 m_k^T x_n - |x_n|^2 (eq 26)."""
        validate_ranges(meas, self.d)
        sl = self.var_slices()
        a = np.asarray(meas.anchors, dtype=float)
        R = np.zeros((len(a), self.dim))
        R[:, self.h_index] = np.asarray(meas.ranges, dtype=float) ** 2 - np.sum(a**2, axis=1)
        R[:, sl[f"x_{n}"]] = 2.0 * a
        R[:, sl[f"{self.lifting}_{n}"]] = -self._norm_sq_coeffs()
        return R

    def get_Q(self, measurements, weights: Sequence | None = None) -> np.ndarray:
        """Q = sum_n sum_k w_k a_k a_k^T over a list of RangeMeasurements (one per position; a
        single RangeMeasurements is accepted when n_positions == 1). Unweighted (w = 1) as in
        eq 26 unless ``weights`` (one array per position) is given."""
        if isinstance(measurements, RangeMeasurements):
            measurements = [measurements]
        if len(measurements) != self.n_positions:
            raise InvalidMeasurement(
                f"need {self.n_positions} RangeMeasurements, got {len(measurements)}"
            )
        Q = np.zeros((self.dim, self.dim))
        for n, meas in enumerate(measurements):
            R = self.residual_rows(meas, n)
            w = (
                np.ones(len(R))
                if weights is None
                else np.asarray(weights[n], dtype=float).reshape(len(R))
            )
            Q += R.T @ (w[:, None] * R)
        return Q

    # ------------------------------------------------------------------ simulation
    def simulate(
        self,
        rng: np.random.Generator,
        noise: float = 0.0,
        n_anchors: int = 10,
        anchors=None,
        theta=None,
    ):
        """Anchors uniform in [0, box]^d (or given), positions from :meth:`sample_theta` (or given),
        ranges |m_k - theta_n| + N(0, noise^2) (clipped at 0). Returns (theta, [RangeMeasurements])."""
        anchors = (
            rng.uniform(0.0, self.box, size=(n_anchors, self.d))
            if anchors is None
            else np.asarray(anchors, float)
        )
        theta = (
            self.sample_theta(rng)
            if theta is None
            else np.asarray(theta, float).reshape(self.n_positions, self.d)
        )
        meas = []
        for p in theta:
            r = np.linalg.norm(anchors - p, axis=1) + noise * rng.normal(size=len(anchors))
            sig = np.full(len(anchors), noise) if noise > 0 else None
            meas.append(
                RangeMeasurements(
                    anchors=anchors.copy(),
                    ranges=np.maximum(r, 0.0),
                    sigmas=sig,
                    ids=np.arange(len(anchors)),
                )
            )
        return theta, meas


def range_cost_roundoff(anchors, ranges, weights, sub_coeffs) -> CostRoundoff:
    """Forward error of ``Q = R^T diag(w) R`` built from the (conditioned) data as stored
    (``problems.base.CostRoundoff``; docs/certificate-radius.md, "Round-off of building Q"):
    P = |R|^T diag(w) |R| with rows ``[d_k^2 + |m_k|^2, 2 |m_k|, |c|]`` (c = ``sub_coeffs``,
    the coefficients of |theta|^2 in the substitution block), sigma = |P|_F >= lambda_max(P).
    Each stored row entry is within gamma_12 of its exact value relative to |R| (centring,
    scaling, squares, one subtraction), each weight within gamma_12 (relative), and the sum of
    N products within gamma_(N+2); normalising and symmetrising add a few u (gamma_q below)."""
    a = np.asarray(anchors, dtype=float)
    r = np.asarray(ranges, dtype=float)
    n = len(r)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float).reshape(n)
    c = np.abs(np.asarray(sub_coeffs, dtype=float).reshape(-1))
    R = np.empty((n, 1 + a.shape[1] + len(c)))
    R[:, 0] = r * r + np.sum(a * a, axis=1)
    R[:, 1 : 1 + a.shape[1]] = 2.0 * np.abs(a)
    R[:, 1 + a.shape[1] :] = c
    P = R.T @ (w[:, None] * R)
    return CostRoundoff(float(np.linalg.norm(P)), gamma(12), gamma(n + 24) + gamma(12))


# ----------------------------------------------------------------------------- conditioning
@dataclass(frozen=True)
class RangeConditioning:
    """Conditioned data: anchors' = (anchors - abar)/s, ranges' = ranges/s; theta' = (theta - abar)/s.
    The cost (eq 26) scales by s^-4; minimisers map one to one."""

    abar: np.ndarray
    scale: float

    def to_conditioned(self, position) -> np.ndarray:
        return (np.asarray(position, dtype=float) - self.abar) / self.scale

    def to_original(self, position) -> np.ndarray:
        return self.scale * np.asarray(position, dtype=float) + self.abar


def condition_ranges(meas: RangeMeasurements) -> tuple[RangeMeasurements, RangeConditioning]:
    """Centre the anchors on their centroid and scale by their RMS distance to it."""
    validate_ranges(meas, np.asarray(meas.anchors).shape[1] if np.ndim(meas.anchors) == 2 else 3)
    abar = meas.anchors.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((meas.anchors - abar) ** 2, axis=1))))
    if not np.isfinite(s) or s < 1e-9:
        s = 1.0
    sig = None if meas.sigmas is None else np.asarray(meas.sigmas) / s
    out = RangeMeasurements(
        anchors=(meas.anchors - abar) / s, ranges=meas.ranges / s, sigmas=sig, ids=meas.ids
    )
    return out, RangeConditioning(abar=abar, scale=s)
