"""Pixel noise (sigma_u, sigma_v, left/right correlation) from post-fit residuals.

Fixed point: with the current noise model, every frame is solved by the package (RANSAC front end
on, certified poses only); the post-fit pixel residuals ``r = measured - project(C m - t)``
(paper 001 eq 38) of the inliers give robust scales (1.4826 * MAD):

- sigma_u from ``u_l`` and ``u_r`` residuals, sigma_v from ``v_l`` and ``v_r``;
- the correlation rho of ``u_l`` and ``u_r`` from the scales of their sum and difference
  (var(r_l + r_r) = 2 s^2 (1 + rho), var(r_l - r_r) = 2 s^2 (1 - rho)):
  ``rho = (s_+^2 - s_-^2) / (s_+^2 + s_-^2)``;
- scales corrected for the 6 pose parameters fitted per frame (``sqrt(3N / (3N - 6F))``).

The model is updated and the frames solved again until sigma changes by less than ``tol``
(relative) and rho by less than ``tol`` (absolute), at most ``shape_iterations`` times.
Per-pixel residuals do not see how much of the noise the 6 pose parameters absorbed (the
leverage differs between disparity and image directions), so the shape (sigma_u, sigma_v, rho) is
then refined by variance-component estimation with the redundancy of each component
(``variance_components.py``, at most ``vce_iterations`` steps, until every ratio is within ``tol``
of 1; a step that drives |rho| to ``MAX_RHO`` is degenerate, e.g. a 5-frame run, and the per-pixel
shape is kept), and the overall scale finally fixed by the robust a-posteriori variance factor: ``f = median_k(J_k / median chi2(3 N_k - 6))`` over the
certified frames (J_k the whitened cost, ``estimators/consistency.py``), sigma <- sigma sqrt(f),
repeated until |f - 1| < ``tol``. Ground truth is never used.

The residuals miss part of the error budget on real recordings (docs/trust.md, "An honest stereo
noise model"); :func:`fit_half_split_noise` fits the sigma scale to the difference of two
estimates from disjoint landmark halves instead, the model the precision gate relies on.
:func:`read_noise_params` reads and validates such a model from a node params YAML.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.stereo import StereoLocalizer
from autotight_ros.geometry.stereo import project
from autotight_ros.types import PointMap, StereoCamera

MAD_SCALE = 1.4826
MAX_RHO = 0.999
MIN_SIGMA_PX = 1e-3


def node_noise_params(sigma_u: float, sigma_v: float, pixel_correlation: float) -> dict:
    """The stereo_localizer's noise parameters (pixel sigmas and left/right correlation)."""
    return {
        "pixel_sigma_u": float(sigma_u),
        "pixel_sigma_v": float(sigma_v),
        "pixel_correlation": float(pixel_correlation),
    }


@dataclass
class StereoNoise:
    sigma_u: float
    sigma_v: float
    pixel_correlation: float
    iterations: int = 0
    n_frames: int = 0  # frames whose certified pose gave residuals (last iteration)
    n_residuals: int = 0  # landmarks behind the estimate (last iteration)
    converged: bool = False
    history: list = field(default_factory=list)

    def params(self) -> dict:
        """Node parameters (stereo_localizer) of this estimate."""
        return node_noise_params(self.sigma_u, self.sigma_v, self.pixel_correlation)


def _mad(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return MAD_SCALE * float(np.median(np.abs(x - np.median(x)))) if len(x) else math.nan


def noise_from_residuals(res: np.ndarray, n_frames: int) -> tuple[float, float, float]:
    """(sigma_u, sigma_v, rho) of post-fit residuals (K, 4) [u_l, v_l, u_r, v_r] of ``n_frames``."""
    k = len(res)
    dof = max(3 * k - 6 * n_frames, 1)
    corr = math.sqrt(3 * k / dof)
    su = _mad(np.concatenate([res[:, 0], res[:, 2]])) * corr
    sv = _mad(np.concatenate([res[:, 1], res[:, 3]])) * corr
    sp, sm = _mad(res[:, 0] + res[:, 2]), _mad(res[:, 0] - res[:, 2])
    rho = (sp**2 - sm**2) / (sp**2 + sm**2) if sp + sm > 0 else 0.0
    return max(su, MIN_SIGMA_PX), max(sv, MIN_SIGMA_PX), float(np.clip(rho, -MAX_RHO, MAX_RHO))


def post_fit_residuals(
    camera: StereoCamera, landmarks: PointMap, frames, config: EstimatorConfig
) -> tuple[np.ndarray, int]:
    """Residuals (K, 4) of the inliers of certified frames and the number of such frames."""
    loc = StereoLocalizer(camera, landmarks, config)
    out, n = [], 0
    for ids, pixels in frames:
        est = loc.localize(ids, pixels)
        if not est.certified or est.pose is None:
            continue
        ids = np.asarray(ids).reshape(-1)
        pts, known = landmarks.lookup(ids)
        keep = known & ~np.isin(ids, np.asarray(est.outlier_ids, dtype=ids.dtype))
        pred = project(camera, pts[keep] @ est.pose.C.T - est.pose.t)
        r = np.asarray(pixels, dtype=float)[keep] - pred
        r = r[np.all(np.isfinite(r), axis=1)]
        if len(r):
            out.append(r)
            n += 1
    return (np.vstack(out) if out else np.zeros((0, 4))), n


def variance_component_step(
    camera: StereoCamera, landmarks: PointMap, frames, config: EstimatorConfig
) -> tuple[StereoCamera, np.ndarray, int]:
    """One variance-component step (``variance_components.py``) over the certified frames:
    (updated camera, ratios of the three components, number of frames used)."""
    from .variance_components import camera_parameters, components_from_camera, frame_sums

    theta = components_from_camera(camera)
    loc = StereoLocalizer(camera, landmarks, config)
    q, r, n = np.zeros(3), np.zeros(3), 0
    for ids, pixels in frames:
        est = loc.localize(ids, pixels)
        if not est.certified or est.pose is None:
            continue
        ids = np.asarray(ids).reshape(-1)
        pixels = np.asarray(pixels, dtype=float)
        pts, known = landmarks.lookup(ids)
        keep = (
            known
            & ~np.isin(ids, np.asarray(est.outlier_ids, dtype=ids.dtype))
            & np.all(np.isfinite(pixels), axis=1)
            & (pixels[:, 0] - pixels[:, 2] > 0)
        )
        if keep.sum() < 3:
            continue
        qi, ri = frame_sums(
            camera,
            theta,
            pixels[keep],
            pts[keep] @ est.pose.C.T - est.pose.t,
            pts[keep],
            est.pose.C,
        )
        q, r, n = q + qi, r + ri, n + 1
    if n == 0 or not np.all(r > 0):
        return camera, np.full(3, math.nan), n
    ratios = q / r
    su, sv, rho = camera_parameters(theta * ratios)
    rho = float(np.clip(rho, -MAX_RHO, MAX_RHO))
    return (
        replace(
            camera,
            sigma_u=max(su, MIN_SIGMA_PX),
            sigma_v=max(sv, MIN_SIGMA_PX),
            pixel_correlation=rho,
        ),
        ratios,
        n,
    )


def variance_factor(
    camera: StereoCamera, landmarks: PointMap, frames, config: EstimatorConfig
) -> tuple[float, int]:
    """(robust variance factor f, number of certified frames) of the noise model ``camera``."""
    from scipy.stats import chi2

    loc = StereoLocalizer(camera, landmarks, config)
    ratios = []
    for ids, pixels in frames:
        est = loc.localize(ids, pixels)
        if est.certified and est.chi2_dof > 0 and math.isfinite(est.chi2):
            ratios.append(est.chi2 / chi2.median(est.chi2_dof))
    return (float(np.median(ratios)) if ratios else math.nan), len(ratios)


def calibrate_stereo(
    camera: StereoCamera,
    landmarks: PointMap,
    frames: Iterable,
    *,
    config: EstimatorConfig | None = None,
    max_iterations: int = 8,
    tol: float = 0.02,
    max_frames: int = 300,
    min_landmarks: int = 5,
    shape_iterations: int = 4,
    vce_iterations: int = 10,
) -> StereoNoise:
    """Fixed-point estimate of the stereo pixel noise (module docstring); ``frames`` yields
    ``(ids, pixels)``; at most ``max_frames`` frames (evenly spaced) with >= ``min_landmarks``."""
    frames = [
        (np.asarray(i), np.asarray(p, dtype=float))
        for i, p in frames
        if int(landmarks.lookup(i)[1].sum()) >= min_landmarks
    ]
    if not frames:
        raise ValueError(f"no frame with at least {min_landmarks} known landmarks to calibrate on")
    if len(frames) > max_frames:
        frames = [frames[k] for k in np.linspace(0, len(frames) - 1, max_frames).astype(int)]
    config = config or EstimatorConfig(ransac=True)
    cam = camera
    noise = StereoNoise(cam.sigma_u, cam.sigma_v, cam.pixel_correlation)
    it = 0
    for it in range(1, min(shape_iterations, max_iterations) + 1):
        res, n = post_fit_residuals(cam, landmarks, frames, config)
        if n == 0:
            raise ValueError(
                f"calibration: no certified frame with the noise model "
                f"sigma=({cam.sigma_u:.3g}, {cam.sigma_v:.3g}) px, rho={cam.pixel_correlation:.3g}"
            )
        su, sv, rho = noise_from_residuals(res, n)
        noise.history.append(
            {"sigma_u": su, "sigma_v": sv, "pixel_correlation": rho, "n_frames": n}
        )
        done = (
            abs(su - cam.sigma_u) <= tol * cam.sigma_u
            and abs(sv - cam.sigma_v) <= tol * cam.sigma_v
            and abs(rho - cam.pixel_correlation) <= tol
        )
        cam = replace(cam, sigma_u=su, sigma_v=sv, pixel_correlation=rho)
        noise = StereoNoise(su, sv, rho, it, n, len(res), done, noise.history)
        if done:
            break
    shape_cam, shape_noise = cam, noise
    for _ in range(vce_iterations):
        new, ratios, n = variance_component_step(cam, landmarks, frames, config)
        if not np.all(np.isfinite(ratios)):
            break
        if (
            abs(new.pixel_correlation) >= MAX_RHO
        ):  # degenerate (too few frames): keep the per-pixel shape
            cam, noise = shape_cam, shape_noise
            noise.history.append(
                {
                    "variance_components": ratios.tolist(),
                    "rejected": f"|rho| reached {MAX_RHO}: per-pixel shape kept",
                    "n_frames": n,
                }
            )
            break
        cam = new
        noise.history.append(
            {
                "variance_components": ratios.tolist(),
                "sigma_u": cam.sigma_u,
                "sigma_v": cam.sigma_v,
                "pixel_correlation": cam.pixel_correlation,
                "n_frames": n,
            }
        )
        noise = StereoNoise(
            cam.sigma_u,
            cam.sigma_v,
            cam.pixel_correlation,
            noise.iterations,
            n,
            noise.n_residuals,
            False,
            noise.history,
        )
        if np.all(np.abs(ratios - 1.0) < tol):
            break
    first_rescale = it + 1
    for it in range(first_rescale, max_iterations + 1):
        f, n = variance_factor(cam, landmarks, frames, config)
        if not math.isfinite(f) or f <= 0:
            break
        s = math.sqrt(f)
        cam = replace(cam, sigma_u=cam.sigma_u * s, sigma_v=cam.sigma_v * s)
        noise.history.append(
            {"variance_factor": f, "sigma_u": cam.sigma_u, "sigma_v": cam.sigma_v, "n_frames": n}
        )
        noise = StereoNoise(
            cam.sigma_u,
            cam.sigma_v,
            cam.pixel_correlation,
            it,
            n,
            noise.n_residuals,
            abs(f - 1.0) < tol,
            noise.history,
        )
        if noise.converged:
            break
    return noise


def calibrated_recording_camera(
    camera: StereoCamera, landmarks: PointMap, frames, start_sigma_px=None
) -> tuple[StereoCamera, dict]:
    """Converters: (camera with the calibrated noise, info entry describing the estimate).
    ``frames`` are StereoFrames; ``start_sigma_px`` (default: the camera's) starts the fixed point.
    When the recording cannot be calibrated (e.g. a short slice without frames of >= 5 landmarks)
    the start model is kept and the info says why (``calibrated: false``)."""
    cam0 = (
        camera
        if start_sigma_px is None
        else replace(camera, sigma_u=start_sigma_px, sigma_v=start_sigma_px)
    )
    try:
        noise = calibrate_stereo(cam0, landmarks, ((f.ids, f.pixels) for f in frames))
    except ValueError as err:
        return cam0, {
            "calibrated": False,
            "reason": f"{err}; start model kept",
            "sigma_u": cam0.sigma_u,
            "sigma_v": cam0.sigma_v,
            "pixel_correlation": cam0.pixel_correlation,
        }
    info = {
        "calibrated": True,
        "method": "autotight-calibrate fixed point on post-fit residuals of certified poses "
        "(calibration/stereo_noise.py); ground truth not used",
        "sigma_u": noise.sigma_u,
        "sigma_v": noise.sigma_v,
        "pixel_correlation": noise.pixel_correlation,
        "iterations": noise.iterations,
        "converged": noise.converged,
        "n_frames": noise.n_frames,
    }
    return replace(
        camera,
        sigma_u=noise.sigma_u,
        sigma_v=noise.sigma_v,
        pixel_correlation=noise.pixel_correlation,
    ), info


#: quantile of the split-difference statistic that the half-split scale fit matches
HALF_SPLIT_QUANTILE = 0.95
#: variance inflation of the half-split fit for unseen data: fitted on the first half of
#: eight_s3, zigzag_s3 and loop-2d_s5, the second half's split coverage was 65-90 % at 1.0
#: and 92-100 % at 2.0 (docs/trust.md, "An honest stereo noise model")
HALF_SPLIT_MARGIN = 2.0
#: node parameters of the stereo noise model and their admissible ranges (``read_noise_params``)
NOISE_PARAMS = ("pixel_sigma_u", "pixel_sigma_v", "pixel_correlation")
MAX_NOISE_FILE_BYTES = 1 << 20


def split_statistics(
    camera: StereoCamera,
    landmarks: PointMap,
    frames: Iterable,
    config: EstimatorConfig | None = None,
    min_half: int = 4,
) -> np.ndarray:
    """d2 = d^T (Sigma_1 + Sigma_2)^-1 d of every frame whose two landmark halves (alternating in
    id order) are both certified: d the chart difference of the two half estimates (paper 001
    eq 45 covariances; the halves share no pixel and no landmark, so d ~ N(0, Sigma_1 + Sigma_2)
    and d2 ~ chi2(6) when the noise model is right)."""
    from autotight_ros.estimators.pixel_consistency import chart_difference

    loc = StereoLocalizer(camera, landmarks, config or EstimatorConfig())
    out = []
    for ids, pixels in frames:
        ids, pixels = np.asarray(ids).reshape(-1), np.asarray(pixels, dtype=float)
        order = np.argsort(ids, kind="stable")
        if len(order) < 2 * min_half:
            continue
        ests = [loc.localize(ids[h], pixels[h]) for h in (order[0::2], order[1::2])]
        if not all(e.certified and e.pose is not None and e.covariance is not None for e in ests):
            continue
        d = chart_difference(ests[0].pose, ests[1].pose)
        try:
            out.append(float(d @ np.linalg.solve(ests[0].covariance + ests[1].covariance, d)))
        except np.linalg.LinAlgError:
            continue
    return np.asarray(out, dtype=float)


@dataclass
class HalfSplitNoise:
    """Result of :func:`fit_half_split_noise`: the scaled noise model and its fit history."""

    sigma_u: float
    sigma_v: float
    pixel_correlation: float
    scale: float  # sigma / start sigma
    n_split_frames: int
    converged: bool
    history: list = field(default_factory=list)

    def params(self) -> dict:
        """Node parameters (stereo_localizer) of this estimate."""
        return node_noise_params(self.sigma_u, self.sigma_v, self.pixel_correlation)


def fit_half_split_noise(
    camera: StereoCamera,
    landmarks: PointMap,
    frames: Iterable,
    *,
    config: EstimatorConfig | None = None,
    quantile: float = HALF_SPLIT_QUANTILE,
    min_split_frames: int = 5,
    max_iterations: int = 6,
    tol: float = 0.05,
    min_half: int = 4,
    blocks: int = 4,
    margin: float = HALF_SPLIT_MARGIN,
) -> HalfSplitNoise:
    """Scale of the pixel noise fitted to the split differences of ``frames`` ((ids, pixels)).

    The whole noise budget a pose sees (pixel noise, landmark-map error, the tag detector's
    left/right correlation) shows in the difference of two estimates from disjoint landmark
    halves; its statistic d2 (:func:`split_statistics`) scales as 1 / s^2 with the pixel sigma
    scale s (paper 001 eq 45: Sigma is linear in the pixel covariance). The fixed point
    ``s <- s sqrt(q_k(d2) / chi2.ppf(k, 6))`` (k = ``quantile``: the upper part of the
    distribution, so the tail that decides coverage is matched, robust against the few frames
    whose map is wrong) is iterated until |factor - 1| < ``tol``, because the certified set
    changes with s. The frames are cut into ``blocks`` runs in time order and the largest
    block factor is used (the noise budget is not stationary along a run), and the variance is
    finally multiplied by ``margin`` (``HALF_SPLIT_MARGIN``: measured out of sample). The shape
    (sigma_v / sigma_u, rho) is the start camera's. Ground truth is never used."""
    from scipy.stats import chi2

    if not 0.0 < quantile < 1.0:
        raise ValueError(f"quantile must lie in (0, 1), got {quantile}")
    frames = [(np.asarray(i), np.asarray(p, dtype=float)) for i, p in frames]
    if blocks < 1:
        raise ValueError(f"blocks must be >= 1, got {blocks}")
    if not (margin >= 1.0 and math.isfinite(margin)):
        raise ValueError(f"margin must be finite and >= 1, got {margin}")
    target = float(chi2.ppf(quantile, 6))
    edges = np.linspace(0, len(frames), blocks + 1).astype(int)
    cam, scale, history, converged, n = camera, 1.0, [], False, 0
    for _ in range(max_iterations):
        parts = [
            split_statistics(cam, landmarks, frames[a:b], config, min_half)
            for a, b in zip(edges[:-1], edges[1:])
        ]
        d2 = np.concatenate(parts)
        n = len(d2)
        if n < min_split_frames:
            raise ValueError(
                f"half-split noise fit: {n} frames with two certified halves of >= {min_half} "
                f"landmarks (need {min_split_frames})"
            )
        factors = [float(np.quantile(p, quantile)) / target for p in parts if len(p) >= 3]
        f = max(factors) if factors else float(np.quantile(d2, quantile)) / target
        history.append(
            {
                "scale": scale,
                "factor": f,
                "block_factors": factors,
                "split_frames": n,
                "mean_d2_over_6": float(d2.mean() / 6),
            }
        )
        if not (math.isfinite(f) and f > 0):
            break
        scale *= math.sqrt(f)
        cam = replace(camera, sigma_u=camera.sigma_u * scale, sigma_v=camera.sigma_v * scale)
        if abs(f - 1.0) < tol:
            converged = True
            break
    scale *= math.sqrt(margin)
    history.append({"margin": margin, "scale": scale})
    return HalfSplitNoise(
        camera.sigma_u * scale,
        camera.sigma_v * scale,
        camera.pixel_correlation,
        scale,
        n,
        converged,
        history,
    )


def validate_noise_params(params: dict, source: str = "noise parameters") -> dict:
    """The stereo noise model of a node-parameter mapping, checked: ``pixel_sigma_u`` and
    ``pixel_sigma_v`` finite and > 0 [px], ``pixel_correlation`` finite in (-1, 1) (paper 001
    eq 40 needs a positive-definite pixel covariance); raises ValueError naming ``source``."""
    out = {}
    for name in NOISE_PARAMS:
        if name not in params:
            if name == "pixel_correlation":
                out[name] = 0.0
                continue
            raise ValueError(f"{source}: missing {name}")
        v = params[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{source}: {name} must be a number, got {v!r}")
        v = float(v)
        ok = -1.0 < v < 1.0 if name == "pixel_correlation" else (v > 0 and math.isfinite(v))
        if not ok:
            rng = "in (-1, 1)" if name == "pixel_correlation" else "finite and > 0"
            raise ValueError(f"{source}: {name} must be {rng}, got {v!r}")
        out[name] = v
    return out


def read_noise_params(path, node: str = "stereo_localizer") -> dict:
    """The stereo noise model of a ROS 2 params YAML (``autotight-calibrate --node stereo``:
    ``<node>: ros__parameters: {pixel_sigma_u, pixel_sigma_v, pixel_correlation}``), read with
    ``yaml.safe_load`` (at most ``MAX_NOISE_FILE_BYTES``) and validated (``validate_noise_params``); ValueError otherwise."""
    from pathlib import Path

    import yaml

    path = Path(path)
    try:
        if path.stat().st_size > MAX_NOISE_FILE_BYTES:
            raise ValueError(f"{path}: larger than {MAX_NOISE_FILE_BYTES} bytes")
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ValueError(f"cannot read stereo noise file {path}: {err}") from None
    section = data.get(node, data.get("/**")) if isinstance(data, dict) else None
    params = section.get("ros__parameters") if isinstance(section, dict) else None
    if not isinstance(params, dict):
        raise ValueError(f"{path}: expected '{node}: ros__parameters: {{pixel_sigma_u, ...}}'")
    return validate_noise_params(params, str(path))
