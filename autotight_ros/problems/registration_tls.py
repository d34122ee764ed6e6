"""Truncated-least-squares point-point (rPPR) and point-line (rPLR) registration, lifted with
inlier indicators and the sparse-Lasserre products ``z_i = w_i theta`` (paper 000 VI-D, eq 40-43).

State ``theta = [t (3), vec(C) (9, column-major)]`` with ``C`` in SO(3), and one indicator
``w_i in {-1, 1}`` per matched pair ``(p_i, y_i)`` (1: inlier). Residual (eq 40)
``e_i = C p_i + t - y_i = A_i [h, theta]`` with ``A_i = [-y_i, I3, p_i^T kron I3]``; cost (eq 42,
with the squared residual norm as the robustified quantity)::

    f = sum_i (1 + w_i)/2 |e_i|^2 / beta^2 + (1 - w_i)/2

Point-line (``residual="point-line"``, eq 41): the targets are unit directions ``v_i`` of the
landmarks ``p_i`` seen from the camera, ``e_i = (I - v_i v_i^T)(C p_i + t) = P_i A_i [h, theta]``
with ``A_i = [0, I3, p_i^T kron I3]``. The lifted vector and every constraint are the same for
both residuals (only Q differs), so the two problems share their templates.

Lifted vector (eq 43, blocks): ``h``, ``t`` (3), ``c`` (9), ``w_i`` (1 each), then
``z_i = w_i [t, c]`` (12 each), so ``w_i |e_i|^2 = (A_i [h, theta])^T (A_i [w_i, z_i])`` is
quadratic. Size ``13 + 13 N``. Primary constraints: ``C^T C = I`` (6), handedness
``c_1 x c_2 = h c_3`` (3) and ``w_i^2 = h^2`` (N); the substitution ``h z_i = w_i theta`` and all
redundant relations are left to AutoTight / AutoTemplate (``learning/specs.py``, problem ``rppr``).
The domain restriction ``|t| <= T`` of [7] (an inequality, for the Archimedean condition) is not
imposed.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from autotight_ros.geometry.so3 import hat, project_so3, random_rotation
from autotight_ros.linalg.sym_sparse import sym_csr
from autotight_ros.problems.base import Lifter
from autotight_ros.types import InvalidMeasurement

#: truncation threshold beta of the learning example (10 x the inlier noise 1e-2 of table II)
DEFAULT_BETA = 0.1


@dataclass
class RegistrationMeasurements:
    """Matched points: ``points`` p_i (N, 3) in the source frame, ``targets`` y_i (N, 3)."""

    points: np.ndarray
    targets: np.ndarray


def _check(meas: RegistrationMeasurements, n: int) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(meas.points, dtype=float)
    y = np.asarray(meas.targets, dtype=float)
    if p.shape != (n, 3) or y.shape != (n, 3):
        raise InvalidMeasurement(
            f"need points and targets of shape ({n}, 3), got {p.shape}, {y.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
        raise InvalidMeasurement("registration data contains non-finite values")
    return p, y


RESIDUALS = ("point", "point-line")


def residual_matrix(p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A (3, 13) with A [h, t, vec(C)] = C p + t - y h."""
    return np.hstack(
        [-np.asarray(y, float).reshape(3, 1), np.eye(3), np.kron(p.reshape(1, 3), np.eye(3))]
    )


class RegistrationTLSLifter(Lifter):
    """TLS point-point registration lifter for ``n_points`` matches (module docstring)."""

    name = "registration_tls"

    def __init__(
        self,
        n_points: int = 4,
        beta: float = DEFAULT_BETA,
        box: float = 1.0,
        residual: str = "point",
    ):
        if n_points < 1:
            raise ValueError("need n_points >= 1")
        if not beta > 0:
            raise ValueError("beta must be > 0")
        if residual not in RESIDUALS:
            raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
        self.n_points, self.beta, self.box = int(n_points), float(beta), float(box)
        self.residual = residual
        dims = {"h": 1, "t": 3, "c": 9}
        for i in range(self.n_points):
            dims[f"w_{i}"] = 1
        for i in range(self.n_points):
            dims[f"z_{i}"] = 12
        super().__init__(dims)

    # ------------------------------------------------------------------ lifting
    def lift(self, theta) -> np.ndarray:
        """theta = [t (3), vec(C) (9), w_1 .. w_N] -> [h, t, c, w, w_i [t, c] ...]."""
        th = np.asarray(theta, dtype=float).reshape(-1)
        if len(th) != 12 + self.n_points:
            raise ValueError(f"theta needs {12 + self.n_points} entries, got {len(th)}")
        pose, w = th[:12], th[12:]
        return np.concatenate([[1.0], pose, w] + [wi * pose for wi in w])

    def sample_theta(self, rng: np.random.Generator) -> np.ndarray:
        C = random_rotation(rng)
        return np.concatenate(
            [
                rng.uniform(-self.box, self.box, 3),
                C.reshape(-1, order="F"),
                rng.choice([-1.0, 1.0], size=self.n_points),
            ]
        )

    def theta_from_x(self, x) -> np.ndarray:
        x = self.normalise_h(x)
        sl = self.var_slices()
        C = project_so3(x[sl["c"]].reshape(3, 3, order="F"))
        w = [np.sign(x[sl[f"w_{i}"].start]) or 1.0 for i in range(self.n_points)]
        return np.concatenate([x[sl["t"]], C.reshape(-1, order="F"), w])

    def get_A_primary(self) -> list[sp.csr_matrix]:
        """C^T C = I (6), c_1 x c_2 - h c_3 = 0 (3), w_i^2 - h^2 = 0 (N)."""
        sl, h, n = self.var_slices(), self.h_index, self.dim
        c0 = sl["c"].start

        def col(j):
            return c0 + 3 * j + np.arange(3)

        out = []
        for i in range(3):
            for j in range(i, 3):
                e = {(int(a), int(b)): 1.0 for a, b in zip(col(i), col(j))}
                if i == j:
                    e[(h, h)] = -1.0
                out.append(sym_csr(e, n))
        for r in range(3):
            M = hat(np.eye(3)[r]).T  # (a x b)_r = a^T hat(e_r)^T b
            e = {}
            for a in range(3):
                for b in range(3):
                    if M[a, b] != 0.0:
                        key = (int(col(0)[a]), int(col(1)[b]))
                        e[key] = e.get(key, 0.0) + M[a, b]
            e[(int(col(2)[r]), h)] = -1.0
            out.append(sym_csr(e, n))
        for i in range(self.n_points):
            w = sl[f"w_{i}"].start
            out.append(sym_csr({(w, w): 1.0, (h, h): -1.0}, n))
        return out

    def get_B_domain(self, radius: float | None = None) -> list[sp.csr_matrix]:
        """Domain ``|t| <= T`` of [7] (paper 000 VI-D, the Archimedean condition) as the
        inequality ``|t|^2 - T^2 h^2 <= 0``. Default T: twice the box diagonal (point) or 11
        (point-line, the camera is up to 10 from the landmarks)."""
        if radius is None:
            radius = 11.0 if self.residual == "point-line" else 2.0 * np.sqrt(3.0) * self.box
        sl, h = self.var_slices(), self.h_index
        e = {(int(i), int(i)): 1.0 for i in range(sl["t"].start, sl["t"].stop)}
        e[(h, h)] = -(float(radius) ** 2)
        return [sym_csr(e, self.dim)]

    # ------------------------------------------------------------------ cost
    def get_Q(self, meas: RegistrationMeasurements) -> np.ndarray:
        """Q with x^T Q x = f of the module docstring."""
        p, y = _check(meas, self.n_points)
        sl, h = self.var_slices(), self.h_index
        Q = np.zeros((self.dim, self.dim))
        base = np.arange(0, sl["c"].stop)  # h, t, c
        assert base[0] == h
        for i in range(self.n_points):
            A = self._residual_matrix(p[i], y[i])
            M = A.T @ A / self.beta**2
            u = np.r_[sl[f"w_{i}"].start, np.arange(sl[f"z_{i}"].start, sl[f"z_{i}"].stop)]
            Q[np.ix_(base, base)] += 0.5 * M
            Q[np.ix_(base, u)] += 0.25 * M
            Q[np.ix_(u, base)] += 0.25 * M
            Q[h, h] += 0.5
            Q[h, u[0]] -= 0.25
            Q[u[0], h] -= 0.25
        return Q

    def _residual_matrix(self, p: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(3, 13) matrix with e_i = A [h, theta] (eq 40, or eq 41 with y the direction v)."""
        if self.residual == "point":
            return residual_matrix(p, y)
        v = y / np.linalg.norm(y)
        return (np.eye(3) - np.outer(v, v)) @ residual_matrix(p, np.zeros(3))

    def residuals_sq(
        self, meas: RegistrationMeasurements, C: np.ndarray, t: np.ndarray
    ) -> np.ndarray:
        """|e_i|^2 of every match at the pose (C, t) (eq 40 / 41)."""
        p, y = _check(meas, self.n_points)
        q = p @ C.T + t
        if self.residual == "point":
            return np.sum((q - y) ** 2, axis=1)
        v = y / np.linalg.norm(y, axis=1, keepdims=True)
        return np.sum(q * q, axis=1) - np.sum(q * v, axis=1) ** 2

    def cost(self, meas: RegistrationMeasurements, theta) -> float:
        """f evaluated directly (no lifting)."""
        th = np.asarray(theta, float).reshape(-1)
        C, t, w = th[3:12].reshape(3, 3, order="F"), th[:3], th[12:]
        r2 = self.residuals_sq(meas, C, t)
        return float(np.sum(0.5 * (1 + w) * r2 / self.beta**2 + 0.5 * (1 - w)))

    # ------------------------------------------------------------------ simulation
    def simulate(
        self,
        rng: np.random.Generator,
        noise: float = 1e-2,
        n_outliers: int = 1,
        outlier_noise: float = 1.0,
        **kw,
    ):
        """Pose ``C`` uniform, ``t`` and points in [-box, box]^3, ``y_i = C p_i + t + N(0, noise^2)``;
        ``n_outliers`` of them get an extra N(0, outlier_noise^2) (table II: 1e-2 (1e0)).
        Point-line: landmarks N(0, I), camera ``t = [U(0, .1), U(0, .1), U(1, 10)]`` (the field
        of view of [7]), ``v_i`` the unit direction of ``C p_i + t`` plus N(0, noise^2) per
        component, renormalised (outliers: N(0, outlier_noise^2)).
        Returns (theta_gt with the true indicators, RegistrationMeasurements)."""
        n = self.n_points
        if not 0 <= n_outliers <= n:
            raise ValueError("n_outliers must be in [0, n_points]")
        if self.residual == "point-line":
            return self._simulate_point_line(rng, noise, n_outliers, outlier_noise)
        C = random_rotation(rng)
        t = rng.uniform(-self.box, self.box, 3)
        p = rng.uniform(-self.box, self.box, size=(n, 3))
        y = p @ C.T + t + noise * rng.normal(size=(n, 3))
        w = np.ones(n)
        bad = rng.choice(n, size=n_outliers, replace=False)
        y[bad] += outlier_noise * rng.normal(size=(n_outliers, 3))
        w[bad] = -1.0
        theta = np.concatenate([t, C.reshape(-1, order="F"), w])
        return theta, RegistrationMeasurements(points=p, targets=y)

    def _simulate_point_line(
        self, rng: np.random.Generator, noise: float, n_outliers: int, outlier_noise: float
    ) -> tuple[np.ndarray, RegistrationMeasurements]:
        n = self.n_points
        C = random_rotation(rng)
        t = np.array([rng.uniform(0, 0.1), rng.uniform(0, 0.1), rng.uniform(1.0, 10.0)])
        p = rng.normal(size=(n, 3))
        q = p @ C.T + t
        v = q / np.linalg.norm(q, axis=1, keepdims=True)
        sig = np.full((n, 1), float(noise))
        bad = rng.choice(n, size=n_outliers, replace=False)
        sig[bad] = outlier_noise
        v = v + sig * rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        w = np.ones(n)
        w[bad] = -1.0
        theta = np.concatenate([t, C.reshape(-1, order="F"), w])
        return theta, RegistrationMeasurements(points=p, targets=v)


def kabsch(p: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares C in SO(3), t with C p_i + t ~ y_i (Horn / Kabsch via SVD)."""
    pm, ym = p.mean(0), y.mean(0)
    U, _, Vt = np.linalg.svd((p - pm).T @ (y - ym))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    C = Vt.T @ D @ U.T
    return C, ym - C @ pm


def tls_registration_solve(
    lifter: RegistrationTLSLifter, meas: RegistrationMeasurements, init=None
):
    """Global TLS solution by enumeration: for every inlier set of >= 3 matches, Kabsch on it,
    then alternate indicators ``w_i = sign(beta^2 - |e_i|^2)`` and Kabsch to a fixed point; keep
    the cheapest (exponential in N: for the learning examples only). ``init`` is ignored.
    Point-line: the local solution from ``init`` (IV-C), :func:`tls_point_line_solve`."""
    if lifter.residual == "point-line":
        if init is None:
            raise ValueError("point-line TLS needs an initial theta")
        return tls_point_line_solve(lifter, meas, init)
    p, y = _check(meas, lifter.n_points)
    n, best, best_cost = lifter.n_points, None, np.inf
    for k in range(n, 2, -1):
        for subset in itertools.combinations(range(n), k):
            inl = np.zeros(n, bool)
            inl[list(subset)] = True
            for _ in range(10):
                C, t = kabsch(p[inl], y[inl])
                new = np.sum((p @ C.T + t - y) ** 2, 1) <= lifter.beta**2
                if np.array_equal(new, inl) or new.sum() < 3:
                    break
                inl = new
            w = np.where(np.sum((p @ C.T + t - y) ** 2, 1) <= lifter.beta**2, 1.0, -1.0)
            th = np.concatenate([t, C.reshape(-1, order="F"), w])
            c = lifter.cost(meas, th)
            if c < best_cost:
                best, best_cost = th, c
    if best is None:
        raise InvalidMeasurement("TLS registration needs at least 3 matches")
    return best


def _point_line_fit(
    p: np.ndarray, v: np.ndarray, C0: np.ndarray, t0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton-type least squares of sum |(I - v v^T)(C p + t)|^2 from (C0, t0)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    P = np.eye(3)[None] - v[:, :, None] * v[:, None, :]

    def pose(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return Rotation.from_rotvec(z[:3]).as_matrix() @ C0, t0 + z[3:]

    def res(z: np.ndarray) -> np.ndarray:
        C, t = pose(z)
        return np.einsum("nij,nj->ni", P, p @ C.T + t).ravel()

    z = least_squares(res, np.zeros(6), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    return pose(z)


def tls_point_line_solve(
    lifter: RegistrationTLSLifter, meas: RegistrationMeasurements, init: np.ndarray
) -> np.ndarray:
    """rPLR solution: for every inlier set of >= 3 matches, a point-line fit from the pose of
    ``init`` (full theta), then alternate indicators ``w_i = sign(beta^2 - |e_i|^2)`` and refits
    to a fixed point (at most 10 rounds); keep the cheapest (exponential in N: learning examples
    only). From ground truth this is the global TLS solution of the examples (a local start with
    the true indicators alone can miss it: an outlier within beta of a nearby pose)."""
    p, y = _check(meas, lifter.n_points)
    v = y / np.linalg.norm(y, axis=1, keepdims=True)
    th = np.asarray(init, float).reshape(-1)
    if len(th) != 12 + lifter.n_points:
        raise ValueError(f"init needs {12 + lifter.n_points} entries, got {len(th)}")
    C0, t0 = project_so3(th[3:12].reshape(3, 3, order="F")), th[:3].copy()
    n, best, best_cost = lifter.n_points, None, np.inf
    for k in range(n, 2, -1):
        for subset in itertools.combinations(range(n), k):
            inl = np.zeros(n, bool)
            inl[list(subset)] = True
            C, t = C0, t0
            for _ in range(10):
                C, t = _point_line_fit(p[inl], v[inl], C, t)
                new = lifter.residuals_sq(meas, C, t) <= lifter.beta**2
                if np.array_equal(new, inl) or new.sum() < 3:
                    break
                inl = new
            w = np.where(lifter.residuals_sq(meas, C, t) <= lifter.beta**2, 1.0, -1.0)
            cand = np.concatenate([t, C.reshape(-1, order="F"), w])
            c = lifter.cost(meas, cand)
            if c < best_cost:
                best, best_cost = cand, c
    assert best is not None  # n >= 3: the full set is always tried
    return best
