"""Matrix-weighted Wahba problem, single pose (paper 001 Problem 18, appendix D).

Lifted vector ``x = [vec(C) (9, column-major: c1, c2, c3), t (3), h (1)]``. The error of landmark
k is ``e_k = m~_k - C m_k + t = B_k x`` with ``B_k = [-(m_k^T kron I3), I3, m~_k]``, so the cost
``sum_k e_k^T W_k e_k = x^T Q x`` with ``Q = sum_k B_k^T W_k B_k`` (appendix D).
Pose convention (paper 001 eq 5): camera point = ``C m - t`` (see ``autotight_ros.types``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

# PAPER_TABLE_II_CAMERA (paper 001 table II) lives in geometry/; still importable from here
from autotight_ros.geometry.cameras import PAPER_TABLE_II_CAMERA
from autotight_ros.geometry.so3 import hat, project_so3, random_rotation
from autotight_ros.geometry.stereo import project, triangulate
from autotight_ros.kernels.wahba_terms import wahba_cost_matrix as _cost_matrix_kernel
from autotight_ros.linalg.prune import linearly_independent_subset
from autotight_ros.linalg.sym_sparse import sym_csr
from autotight_ros.problems.base import CostRoundoff, Lifter, gamma
from autotight_ros.types import InvalidMeasurement, Pose, StereoCamera, WahbaMeasurements

N_VARS = 13
C_SLICE, T_SLICE, H_INDEX = slice(0, 9), slice(9, 12), 12


def _col(j: int) -> np.ndarray:
    """Indices of column j (0-based) of C in x."""
    return np.arange(3 * j, 3 * j + 3)


def _row(i: int) -> np.ndarray:
    """Indices of row i (0-based) of C in x (column-major vec)."""
    return np.array([i, 3 + i, 6 + i])


def _bilinear(idx_a, idx_b, M: np.ndarray, entries: dict) -> None:
    """Add the term a^T M b (a = x[idx_a], b = x[idx_b]) to a sym_csr entries dict."""
    for r in range(3):
        for c in range(3):
            if M[r, c] != 0.0:
                key = (int(idx_a[r]), int(idx_b[c]))
                entries[key] = entries.get(key, 0.0) + M[r, c]


def _inner_minus_delta(idx_a, idx_b, delta: float) -> sp.csr_matrix:
    """Constraint a^T b - delta h^2 = 0."""
    e: dict = {}
    _bilinear(idx_a, idx_b, np.eye(3), e)
    if delta:
        e[(H_INDEX, H_INDEX)] = e.get((H_INDEX, H_INDEX), 0.0) - delta
    return sym_csr(e, N_VARS)


def _cross_constraints(j: int, k: int, l: int) -> list[sp.csr_matrix]:
    """Rows of c_j x c_k - c_l h = 0 (columns 0-based); (a x b)_r = a^T hat(e_r)^T b."""
    out = []
    for r in range(3):
        e: dict = {}
        _bilinear(_col(j), _col(k), hat(np.eye(3)[r]).T, e)
        e[(int(_col(l)[r]), H_INDEX)] = -1.0
        out.append(sym_csr(e, N_VARS))
    return out


def orthogonality_constraints(rows: bool = False) -> list[sp.csr_matrix]:
    """C^T C = I (columns, rows=False) or C C^T = I (rows=True): 6 matrices, upper triangle."""
    idx = _row if rows else _col
    return [
        _inner_minus_delta(idx(i), idx(j), 1.0 if i == j else 0.0)
        for i in range(3)
        for j in range(i, 3)
    ]


def residuals(meas: WahbaMeasurements, pose: Pose) -> np.ndarray:
    """e_k = m~_k - C m_k + t, shape (N,3) (paper 001 eq 18)."""
    return meas.points - meas.landmarks @ pose.C.T + pose.t


def cost(meas: WahbaMeasurements, pose: Pose) -> float:
    """sum_k e_k^T W_k e_k evaluated directly (not through Q)."""
    e = residuals(meas, pose)
    return float(np.einsum("ni,nij,nj->", e, meas.weights, e))


def validate_measurements(meas: WahbaMeasurements) -> None:
    """Raise InvalidMeasurement unless shapes agree and every entry is finite."""
    m, p, W = (np.asarray(a, dtype=float) for a in (meas.landmarks, meas.points, meas.weights))
    n = len(m)
    if m.shape != (n, 3) or p.shape != (n, 3) or W.shape != (n, 3, 3):
        raise InvalidMeasurement(
            f"Wahba data needs landmarks (N,3), points (N,3), weights (N,3,3); got {m.shape}, {p.shape}, {W.shape}"
        )
    if n == 0:
        raise InvalidMeasurement("Wahba problem has no measurements")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(p)) and np.all(np.isfinite(W))):
        raise InvalidMeasurement("Wahba data contains non-finite values")


class WahbaLifter(Lifter):
    """Lifter for the single-pose matrix-weighted Wahba problem; theta is a :class:`Pose`."""

    name = "wahba"

    def __init__(self):
        super().__init__({"c": 9, "t": 3, "h": 1})

    def lift(self, theta: Pose) -> np.ndarray:
        C = np.asarray(theta.C, dtype=float)
        return np.concatenate(
            [C.reshape(-1, order="F"), np.asarray(theta.t, dtype=float).reshape(3), [1.0]]
        )

    def sample_theta(self, rng: np.random.Generator) -> Pose:
        return Pose(C=random_rotation(rng), t=rng.uniform(-3.0, 3.0, size=3))

    def get_A_primary(self) -> list[sp.csr_matrix]:
        """O(3) (6 matrices, C^T C = I) + handedness c1 x c2 - c3 = 0 (3 matrices)."""
        return orthogonality_constraints(rows=False) + _cross_constraints(0, 1, 2)

    def analytic_redundant_constraints(self, independent: bool = False) -> list[sp.csr_matrix]:
        """Paper 001 eq 25: C C^T = I (6), c2 x c3 = c1 and c3 x c1 = c2 (6), and
        |c_j|^2 = |r_k|^2 for all j, k (9): 21 matrices.

        Eq 25c is a linear combination of the diagonal orthogonality constraints (and one
        diagonal of 25a is too, since trace(C^T C) = trace(C C^T)). ``independent=True`` drops
        every matrix linearly dependent on A0, the primary set and the earlier redundant ones,
        leaving 11 (5 of 25a, 6 of 25b), which interior-point solvers prefer.
        """
        red = (
            orthogonality_constraints(rows=True)
            + _cross_constraints(1, 2, 0)
            + _cross_constraints(2, 0, 1)
        )
        for j in range(3):
            for k in range(3):
                e: dict = {}
                _bilinear(_col(j), _col(j), np.eye(3), e)
                _bilinear(_row(k), _row(k), -np.eye(3), e)
                red.append(sym_csr(e, N_VARS))
        if not independent:
            return red
        prim = [self.get_A0()] + self.get_A_primary()
        keep = linearly_independent_subset(prim + red)
        return [red[k - len(prim)] for k in keep if k >= len(prim)]

    def get_Q(self, measurements: WahbaMeasurements) -> np.ndarray:
        """Q = sum_k B_k^T W_k B_k (appendix D), 13x13 dense, symmetric."""
        validate_measurements(measurements)
        W = np.asarray(measurements.weights, dtype=float)
        return wahba_cost_matrix(
            measurements.landmarks, measurements.points, 0.5 * (W + np.swapaxes(W, 1, 2))
        )

    def theta_from_x(self, x) -> Pose:
        """Pose from x: divide by h, project vec(C) onto SO(3)."""
        x = self.normalise_h(x)
        C = project_so3(x[C_SLICE].reshape(3, 3, order="F"))
        return Pose(C=C, t=x[T_SLICE].copy())

    def simulate(self, rng, noise: float = 1.0, **kw):
        """Stereo instance, see :func:`simulate_stereo` (noise = pixel-noise factor)."""
        return simulate_stereo(rng, noise=noise, **kw)


def wahba_cost_matrix(landmarks, points, weights) -> np.ndarray:
    """Q = sum_k B_k^T W_k B_k (13x13) for *symmetric* W_k without forming B (no validation):
    with a_k = [-m_k, 1], ``Q[(j,a),(l,b)] = sum_k a_kj a_kl W_k[a,b]`` (paper 001 appendix D),
    one O(N) pass in ``kernels.wahba_terms.wahba_cost_matrix``."""
    return _cost_matrix_kernel(
        np.ascontiguousarray(landmarks, dtype=float),
        np.ascontiguousarray(points, dtype=float),
        np.ascontiguousarray(weights, dtype=float),
    )


def wahba_cost_roundoff(landmarks, points, weights, p_bar=None) -> CostRoundoff:
    """Forward error of the conditioned ``Q = sum_k B_k^T W_k B_k`` (shifted by p_bar:
    ``T^T Q T``) built from the data as stored (``problems.base.CostRoundoff``;
    docs/certificate-radius.md, "Round-off of building Q"): P = sum_k Abar_k^T |W_k| Abar_k with
    ``Abar_k = [|m_k| kron I, I, |p_k| + |p_bar|]`` (= |B_k| |T|), sigma = |P|_F. Stored data
    entries are within gamma_8 of their exact values (centring, scaling), the weights within
    gamma_4 (symmetrising, scaling), the N-term sums of 4-fold products within gamma_(N+8), the
    shift, the scaling by s^2, normalising and symmetrising within a few u more (gamma_q)."""
    m = np.abs(np.ascontiguousarray(landmarks, dtype=float))
    p = np.abs(np.ascontiguousarray(points, dtype=float))
    if p_bar is not None:
        p = p + np.abs(np.asarray(p_bar, dtype=float)).reshape(1, 3)
    W = np.abs(np.ascontiguousarray(weights, dtype=float))
    P = _cost_matrix_kernel(np.ascontiguousarray(-m), np.ascontiguousarray(p), W)
    n = len(m)
    return CostRoundoff(float(np.linalg.norm(P)), gamma(8), gamma(n + 28) + gamma(4))


def wahba_B(landmarks, points) -> np.ndarray:
    """B_k = [-(m_k^T kron I3), I3, m~_k] for all k: (N,3,13) with e_k = B_k x."""
    m = np.asarray(landmarks, dtype=float)
    p = np.asarray(points, dtype=float)
    n = len(m)
    B = np.zeros((n, 3, N_VARS))
    eye = np.eye(3)
    for j in range(3):  # C m = sum_j m_j c_j
        B[:, :, 3 * j : 3 * j + 3] = -m[:, j, None, None] * eye
    B[:, :, T_SLICE] = eye
    B[:, :, H_INDEX] = p
    return B


# ----------------------------------------------------------------------------- simulation
def _random_camera_pose(rng, position_range: float = 2.0) -> Pose:
    C = random_rotation(rng)
    return Pose.from_world(C.T, rng.uniform(-position_range, position_range, size=3))


def _cube_points(rng, n, distance, cube_side) -> np.ndarray:
    return np.array([0.0, 0.0, distance]) + rng.uniform(-cube_side / 2, cube_side / 2, size=(n, 3))


def simulate_stereo(
    rng: np.random.Generator,
    noise: float = 1.0,
    n_landmarks: int = 10,
    camera: StereoCamera = PAPER_TABLE_II_CAMERA,
    distance: float = 3.0,
    cube_side: float = 1.0,
    pose: Pose | None = None,
    max_resample: int = 100,
):
    """Noisy stereo Wahba instance (paper 001 VI-B / table II).

    Landmarks are uniform in a cube (side ``cube_side``) centred ``distance`` metres along the
    camera z axis, the pose is random (or given). Pixels from eq 38 plus Gaussian noise of std
    ``noise * (sigma_u, sigma_v)``; triangulated back (eqs 41-43); ``W_k = Sigma_k^{-1}``.
    A landmark whose noisy disparity is not positive is redrawn (same landmark, new noise).
    Returns ``(pose_gt, WahbaMeasurements)``.
    """
    if n_landmarks < 1:
        raise ValueError("need at least one landmark")
    pose = pose or _random_camera_pose(rng)
    p_cam = _cube_points(rng, n_landmarks, distance, cube_side)
    landmarks = (p_cam + pose.t) @ pose.C  # m = C^T (p_cam + t)
    clean = project(camera, p_cam)
    std = noise * np.array([camera.sigma_u, camera.sigma_v, camera.sigma_u, camera.sigma_v])
    pixels = clean + rng.normal(size=clean.shape) * std
    tri = triangulate(camera, pixels)
    for _ in range(max_resample):
        if np.all(tri.valid):
            break
        bad = ~tri.valid
        pixels[bad] = clean[bad] + rng.normal(size=(int(bad.sum()), 4)) * std
        tri = triangulate(camera, pixels)
    else:
        raise InvalidMeasurement(
            "could not draw valid stereo pixels; noise too large for this geometry"
        )
    meas = WahbaMeasurements(
        landmarks=landmarks,
        points=tri.points,
        weights=np.linalg.inv(tri.covariances),
        ids=np.arange(n_landmarks),
    )
    return pose, meas


def simulate_aligned(
    rng: np.random.Generator,
    noise_std: float = 0.1,
    anisotropicity: float = 10.0,
    n_landmarks: int = 10,
    distance: float = 3.0,
    cube_side: float = 1.0,
    pose: Pose | None = None,
):
    """Aligned anisotropic noise (paper 001 VI-A-1, fig 2): every covariance is
    ``Sigma = noise_std^2 diag(1, 1, a^2)`` in the camera frame (ellipsoids along the camera z
    axis, anisotropicity ``a = sqrt(cond(Sigma))``), landmarks as in :func:`simulate_stereo`.
    Returns ``(pose_gt, WahbaMeasurements)`` with ``W_k = Sigma^{-1}``.
    """
    if anisotropicity < 1.0 or noise_std < 0.0:
        raise ValueError("need anisotropicity >= 1 and noise_std >= 0")
    pose = pose or _random_camera_pose(rng)
    p_cam = _cube_points(rng, n_landmarks, distance, cube_side)
    landmarks = (p_cam + pose.t) @ pose.C
    std = noise_std * np.array([1.0, 1.0, anisotropicity])
    points = p_cam + rng.normal(size=p_cam.shape) * std
    sig = np.maximum(std, 1e-12)  # noise-free instances still get the anisotropic weights
    W = np.broadcast_to(np.diag(1.0 / sig**2), (n_landmarks, 3, 3)).copy()
    return pose, WahbaMeasurements(
        landmarks=landmarks, points=points, weights=W, ids=np.arange(n_landmarks)
    )


# ----------------------------------------------------------------------------- conditioning
@dataclass(frozen=True)
class WahbaConditioning:
    """Affine change of landmark coordinates used to condition the problem.

    Conditioned data: ``m' = (m - mbar)/s``, ``m~' = m~/s``, ``W' = s^2 W`` (so the cost value is
    unchanged). A pose ``(C, t)`` of the original problem corresponds to ``(C, (t - C mbar)/s)``.
    """

    mbar: np.ndarray
    scale: float

    def to_conditioned(self, pose: Pose) -> Pose:
        return Pose(C=pose.C.copy(), t=(pose.t - pose.C @ self.mbar) / self.scale)

    def to_original(self, pose: Pose) -> Pose:
        return Pose(C=pose.C.copy(), t=self.scale * pose.t + pose.C @ self.mbar)


def condition_wahba(meas: WahbaMeasurements) -> tuple[WahbaMeasurements, WahbaConditioning]:
    """Centre the landmarks and scale lengths by 1/s (s = RMS landmark distance from the centroid).

    Returns the conditioned measurements and the transform that maps solutions back
    (:meth:`WahbaConditioning.to_original`). Normalising Q by its Frobenius norm is done in the
    sdp layer.
    """
    validate_measurements(meas)
    mbar = meas.landmarks.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((meas.landmarks - mbar) ** 2, axis=1))))
    if not np.isfinite(s) or s < 1e-9:
        s = 1.0
    out = WahbaMeasurements(
        landmarks=(meas.landmarks - mbar) / s,
        points=meas.points / s,
        weights=meas.weights * s**2,
        ids=meas.ids,
    )
    return out, WahbaConditioning(mbar=mbar, scale=s)
