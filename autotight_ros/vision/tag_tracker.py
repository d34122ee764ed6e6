"""Fast AprilTag detection in a rectified stereo pair: regions of interest from the last frame,
the right image searched on the left's rows, optional decimation with full-resolution corners.

Per pair (``StereoTagTracker.detect_pair``):

- Left image: searched in boxes around last frame's left detections (each box the tag's bounding
  box grown by ``max(roi_margin_px, side / 2)``; boxes merged where one box costs less than two,
  see ``merge_boxes``), for markers of perimeter 0.5x to 2x those tracked in the box. The whole image is
  searched instead on the first frame, every ``full_frame_period``-th frame (tags that entered the
  view), when no tag was tracked, and again in the same frame when a tracked tag was not found in
  its box (lost or moved further than the margin).
- Right image: a rectified pair sees a point on the same row in both images with positive
  disparity ``u_l - u_r`` (``apriltags`` module docstring). On a tracked pair a tag seen on the
  left is followed into the right image without a search: its left corners shifted by last
  pair's left-right offset, refined by ``cv2.cornerSubPix`` and kept when the corners moved
  little and the right marker image matches the left one (``StereoTagTracker.follow``). Where
  that fails, and on every pair whose left image was searched whole, the tag is searched on the
  right in a box at that predicted position, and, when it has no offset or was not found there,
  in the band of the tag's rows left of its left-image columns. Tags not seen on the left are never associated, so they are not searched.
- ``decimate`` > 1: candidates are found on the image shrunk by that factor (pixel-area mean) and
  their corners refined at full resolution by ``cv2.cornerSubPix`` (window scaled to the tag's
  module size, as OpenCV's own refinement does). Faster, but tags below about
  ``decimate`` x 30 px side are missed (docs/performance.md).
- ``threshold_window_px`` > 0: one adaptive-threshold window of that size instead of OpenCV's
  sweep of windows 3, 13, 23 px (at the detection scale); whole-image searches and boxes that
  hold a tag of side below ``small_tag_px`` add OpenCV's smallest window, 3 px (small tags are
  found with it that the larger window misses).

With ``roi_tracking`` off both images are searched whole every frame (the plain detector).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from autotight_ros.vision.apriltags import FAMILIES

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
# Merge two boxes when their union has at most this many more pixels than the two (one
# detectMarkers call costs about as much as thresholding this many pixels, measured).
MERGE_SLACK_PX = 40_000
# A tracked tag's perimeter may change by this factor between frames.
PERIMETER_CHANGE = 2.0
# Following a tag into the right image (StereoTagTracker.follow): largest corner correction from
# the prediction [px], refinement window, smallest image match, samples per marker side.
FOLLOW_MAX_MOVE_PX = 2.5
FOLLOW_WINDOW_MODULES = 0.5  # half a module: the nearest other corner is a module away
FOLLOW_MIN_NCC = 0.9
FOLLOW_GRID = 16


@dataclass(frozen=True)
class TrackerConfig:
    """Search settings of ``StereoTagTracker`` (module docstring)."""

    roi_tracking: bool = True
    full_frame_period: int = 10
    roi_margin_px: float = 40.0
    decimate: int = 1
    threshold_window_px: int = 13
    small_tag_px: float = 32.0
    refine_corners: bool = True

    def __post_init__(self) -> None:
        if self.full_frame_period < 1:
            raise ValueError(f"full_frame_period must be >= 1, got {self.full_frame_period}")
        if not self.roi_margin_px >= 0:
            raise ValueError(f"roi_margin_px must be >= 0, got {self.roi_margin_px}")
        if not self.small_tag_px >= 0:
            raise ValueError(f"small_tag_px must be >= 0, got {self.small_tag_px}")
        if not 1 <= self.decimate <= 4:
            raise ValueError(f"decimate must be in 1..4, got {self.decimate}")
        if self.threshold_window_px != 0 and (
            self.threshold_window_px < 3 or self.threshold_window_px % 2 == 0
        ):
            raise ValueError(
                f"threshold_window_px must be 0 (OpenCV's sweep) or odd >= 3, "
                f"got {self.threshold_window_px}"
            )


@dataclass(frozen=True)
class Region:
    """Search box ``[x0, x1) x [y0, y1)`` for markers of perimeter ``lo`` .. ``hi`` [px]."""

    x0: int
    y0: int
    x1: int
    y1: int
    lo: float
    hi: float

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def union(self, other: Region) -> Region:
        return Region(
            min(self.x0, other.x0),
            min(self.y0, other.y0),
            max(self.x1, other.x1),
            max(self.y1, other.y1),
            min(self.lo, other.lo),
            max(self.hi, other.hi),
        )


def merge_boxes(regions: list[Region], slack_px: int = MERGE_SLACK_PX) -> list[Region]:
    """Regions merged pairwise (greedily) while the union costs at most ``slack_px`` more
    pixels than the two, or the two overlap; all in one when that costs at most ``slack_px``
    per region saved."""
    if len(regions) < 2:
        return list(regions)
    whole = regions[0]
    for r in regions[1:]:
        whole = whole.union(r)
    if whole.area <= sum(r.area for r in regions) + slack_px * (len(regions) - 1):
        return [whole]
    out = list(regions)
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                u = a.union(b)
                overlap = a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1
                if overlap or u.area <= a.area + b.area + slack_px:
                    out[i] = u
                    del out[j]
                    merged = True
                    break
            if merged:
                break
    return out


def _perimeter(quad: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1)))


class StereoTagTracker:
    """AprilTag detections ``{tag id: corners (4, 2)}`` of each image of a stereo pair, frame to
    frame (module docstring). ``counters``: ``full_frames``, ``roi_frames``, ``lost_fallbacks``
    (full-frame searches because a tracked tag was not found), ``right_followed`` (right tags
    followed from the left without a search), ``right_band_searches``."""

    def __init__(self, family: str = "36h11", config: TrackerConfig | None = None) -> None:
        if family not in FAMILIES:
            raise ValueError(f"unknown AprilTag family '{family}' (one of {sorted(FAMILIES)})")
        self.config = config or TrackerConfig()
        dictionary = cv2.aruco.getPredefinedDictionary(FAMILIES[family])
        # [0]: one window of threshold_window_px; [1]: with OpenCV's smallest window (3 px) as
        # well, for whole images and boxes holding small tags (their modules are a few px)
        window = self.config.threshold_window_px
        self._params = [cv2.aruco.DetectorParameters() for _ in range(2)]
        for k, params in enumerate(self._params):
            if window:
                params.adaptiveThreshWinSizeMin = 3 if k and window > 3 else window
                params.adaptiveThreshWinSizeMax = window
                params.adaptiveThreshWinSizeStep = max(1, window - 3)
            if self.config.refine_corners:  # decimated: refined again at full resolution
                params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._min_rate = float(self._params[0].minMarkerPerimeterRate)
        self._max_rate = float(self._params[0].maxMarkerPerimeterRate)
        self._detectors = [cv2.aruco.ArucoDetector(dictionary, p) for p in self._params]
        self._rates: list[tuple[float, float] | None] = [None, None]
        self._small_perimeter = 4.0 * self.config.small_tag_px
        self._cells = int(dictionary.markerSize) + 2  # one border cell each side
        self.counters: Counter = Counter()
        self.reset()

    def reset(self) -> None:
        """Forget the last frame: the next pair is searched whole."""
        self._left: dict[int, np.ndarray] = {}
        self._offset: dict[int, np.ndarray] = {}  # right - left corners of the last pair
        self._since_full = 0
        self._shape: tuple[int, ...] | None = None

    def take_counters(self) -> Counter:
        """The counters since the last call (and zero them)."""
        out, self.counters = self.counters, Counter()
        return out

    # -- one search ------------------------------------------------------------------------------
    def detect(self, gray: np.ndarray, region: Region | None = None) -> dict[int, np.ndarray]:
        """Tags in ``gray`` (or in ``region`` of it), full-image corners; a tag seen twice is left
        out. Without a region: OpenCV's perimeter limits relative to the whole image."""
        height, width = gray.shape
        size = max(width, height)
        whole = region is None
        if region is None:
            region = Region(0, 0, width, height, self._min_rate * size, self._max_rate * size)
        x0, y0, x1, y1 = region.x0, region.y0, region.x1, region.y1
        f = self.config.decimate
        if f > 1:  # whole decimated pixels
            x0, y0 = x0 - x0 % f, y0 - y0 % f
            x1, y1 = x0 + (x1 - x0) // f * f, y0 + (y1 - y0) // f * f
        if x1 - x0 < 8 * f or y1 - y0 < 8 * f:
            return {}
        crop_size = max(x1 - x0, y1 - y0)  # the rates are relative to the crop's larger side
        rates = (max(region.lo, self._min_rate * size) / crop_size, region.hi / crop_size)
        k = int(whole or region.lo * PERIMETER_CHANGE < self._small_perimeter)
        if rates != self._rates[k]:
            params = self._params[k]
            params.minMarkerPerimeterRate, params.maxMarkerPerimeterRate = rates
            self._detectors[k].setDetectorParameters(params)
            self._rates[k] = rates
        crop = gray[y0:y1, x0:x1]
        if f > 1:
            crop = cv2.resize(crop, ((x1 - x0) // f, (y1 - y0) // f), interpolation=cv2.INTER_AREA)
        corners, ids, _ = self._detectors[k].detectMarkers(crop)
        if ids is None:
            return {}
        found: dict[int, np.ndarray] = {}
        repeated: set[int] = set()
        for tag, quad in zip(ids.reshape(-1).tolist(), corners):
            tag_id = int(tag)
            q = np.asarray(quad, dtype=np.float64).reshape(4, 2)
            if f > 1:  # decimated pixel i covers full pixels f*i .. f*i + f - 1
                q = q * f + (f - 1) / 2
            q += (x0, y0)
            if tag_id in found:
                repeated.add(tag_id)
            found[tag_id] = q
        for tag_id in repeated:
            del found[tag_id]
        if f > 1 and self.config.refine_corners:
            for tag_id, q in found.items():
                found[tag_id] = self._refine(gray, q)
        return found

    def _refine(self, gray: np.ndarray, quad: np.ndarray, modules: float = 0.5) -> np.ndarray:
        """Corners refined at full resolution by ``cv2.cornerSubPix``; half window ``modules``
        marker modules, 1 to 5 px. Decimated corners use half a module (the nearest other corner
        of the marker is a module away; they may be off by more than OpenCV's 0.3 module)."""
        module = _perimeter(quad) / (4 * self._cells)
        half = int(max(1, min(5, round(modules * module))))
        pts = np.ascontiguousarray(quad, dtype=np.float32)
        cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), _SUBPIX_CRITERIA)
        return pts.astype(np.float64)

    def detect_in(self, gray: np.ndarray, regions: list[Region]) -> dict[int, np.ndarray]:
        """Tags found in the merged ``regions`` (a tag found in two of them is left out)."""
        found: dict[int, np.ndarray] = {}
        seen: Counter = Counter()
        for region in merge_boxes(regions):
            for tag, quad in self.detect(gray, region).items():
                seen[tag] += 1
                found[tag] = quad
        return {tag: q for tag, q in found.items() if seen[tag] == 1}

    # -- regions ---------------------------------------------------------------------------------
    def regions(
        self, quads: list[np.ndarray], shape: tuple[int, ...], band: bool = False
    ) -> list[Region]:
        """Boxes around ``quads`` grown by ``max(roi_margin_px, side / 2)``, for markers of 0.5x
        to 2x their perimeter; ``band``: the quads' rows, columns from 0 to their right edge (a
        right-image search from left detections)."""
        if not quads:
            return []
        q = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2)
        perimeter = np.linalg.norm(q - np.roll(q, 1, axis=1), axis=2).sum(axis=1)
        m = np.maximum(self.config.roi_margin_px, perimeter / 8)[:, None]
        lo = np.floor(q.min(axis=1) - m).clip(0, None).astype(int)
        hi = np.ceil(q.max(axis=1) + m).astype(int)
        hi[:, 0] = hi[:, 0].clip(None, shape[1])
        hi[:, 1] = hi[:, 1].clip(None, shape[0])
        if band:
            lo[:, 0] = 0
        return [
            Region(
                int(a[0]),
                int(a[1]),
                int(b[0]),
                int(b[1]),
                p / PERIMETER_CHANGE,
                p * PERIMETER_CHANGE,
            )
            for a, b, p in zip(lo, hi, perimeter.tolist())
        ]

    # -- a pair ----------------------------------------------------------------------------------
    def detect_pair(
        self, left: np.ndarray, right: np.ndarray
    ) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """Detections in the left and the right image of one rectified pair (module docstring);
        images of different sizes are searched whole."""
        if not self.config.roi_tracking or left.shape != right.shape:
            self.counters["full_frames"] += 1
            return self.detect(left), self.detect(right)
        if left.shape != self._shape:
            self.reset()
            self._shape = left.shape
        found_l = self._detect_left(left)
        found_r = self._detect_right(right, found_l, left if self._since_full else None)
        self._left = found_l
        self._offset = {t: found_r[t] - found_l[t] for t in found_r}
        return found_l, found_r

    def _detect_left(self, gray: np.ndarray) -> dict[int, np.ndarray]:
        due = self._since_full + 1 >= self.config.full_frame_period
        if self._left and not due:
            found = self.detect_in(gray, self.regions(list(self._left.values()), gray.shape))
            if set(self._left) <= set(found):
                self._since_full += 1
                self.counters["roi_frames"] += 1
                return found
            self.counters["lost_fallbacks"] += 1
        self._since_full = 0
        self.counters["full_frames"] += 1
        return self.detect(gray)

    def _detect_right(
        self, gray: np.ndarray, left: dict[int, np.ndarray], left_gray: np.ndarray | None
    ) -> dict[int, np.ndarray]:
        """Right-image tags of the left tags: followed from the left (``left_gray`` given: a
        tracked pair), else or where that fails detected in predicted boxes, else in bands."""
        shape = gray.shape
        tracked = [t for t in left if t in self._offset]
        found = self.follow(gray, left_gray, left, tracked) if left_gray is not None else {}
        tracked = [t for t in tracked if t not in found]
        if tracked:
            boxes = self.regions([left[t] + self._offset[t] for t in tracked], shape)
            for tag, quad in self.detect_in(gray, boxes).items():
                found.setdefault(tag, quad)
        missing = [t for t in left if t not in found]
        if missing:
            self.counters["right_band_searches"] += 1
            more = self.detect_in(gray, self.regions([left[t] for t in missing], shape, band=True))
            for tag, quad in more.items():
                found.setdefault(tag, quad)
        return {t: q for t, q in found.items() if t in left}

    def follow(
        self,
        right: np.ndarray,
        left_gray: np.ndarray,
        left: dict[int, np.ndarray],
        tags: list[int],
    ) -> dict[int, np.ndarray]:
        """Right corners of ``tags`` without a search: the left corners plus last pair's
        left-right offset (same rows in a rectified pair, disparity changing little between
        pairs), refined by ``cv2.cornerSubPix`` (half window ``FOLLOW_WINDOW_MODULES`` module, at
        most 5 px). Kept only where every corner converged, none moved more than
        ``FOLLOW_MAX_MOVE_PX`` and the right marker matches the
        left one (normalised cross-correlation of the two images sampled on the same
        ``FOLLOW_GRID`` x ``FOLLOW_GRID`` grid of marker coordinates >= ``FOLLOW_MIN_NCC``)."""
        height, width = right.shape
        if not tags:
            return {}
        guess = np.array([left[t] + self._offset[t] for t in tags])  # (N, 4, 2)
        inside = (guess.min(axis=(1, 2)) >= 1) & (guess[..., 0].max(axis=1) <= width - 2)
        inside &= guess[..., 1].max(axis=1) <= height - 2
        tags = [t for t, ok in zip(tags, inside) if ok]
        if not tags:
            return {}
        guess = guess[inside]
        sides = np.linalg.norm(guess - np.roll(guess, 1, axis=1), axis=2).mean(axis=1)
        halves = np.clip(np.round(FOLLOW_WINDOW_MODULES * sides / self._cells), 1, 5).astype(int)
        quads = guess.astype(np.float32)
        for half in np.unique(halves).tolist():  # one cornerSubPix call per window size
            pick = halves == half
            pts = np.ascontiguousarray(quads[pick].reshape(-1, 1, 2))
            cv2.cornerSubPix(right, pts, (half, half), (-1, -1), _SUBPIX_CRITERIA)
            quads[pick] = pts.reshape(-1, 4, 2)
        # cornerSubPix hands back the start where it ran out of its window: not converged
        stuck = np.any(np.all(quads == guess.astype(np.float32), axis=2), axis=1)
        refined = quads.astype(np.float64)
        moved = np.abs(refined - guess).max(axis=(1, 2)) <= FOLLOW_MAX_MOVE_PX
        moved &= ~stuck
        left_quads = np.array([left[t] for t in tags])
        ncc = _ncc_rows(_sample(left_gray, left_quads), _sample(right, refined))
        keep = moved & (ncc >= FOLLOW_MIN_NCC)
        out = {t: q for t, q, ok in zip(tags, refined, keep) if ok}
        self.counters["right_followed"] += len(out)
        return out


def _grid_weights(n: int) -> np.ndarray:
    """(n*n, 4) bilinear weights of the corners at marker coordinates ((i + 0.5) / n, ...)."""
    g = (np.arange(n) + 0.5) / n
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    return np.stack([(1 - u) * (1 - v), u * (1 - v), u * v, (1 - u) * v], axis=1)


_GRID_WEIGHTS = _grid_weights(FOLLOW_GRID)


def _sample(gray: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(N, FOLLOW_GRID**2) intensities of ``gray`` on a grid of bilinear marker coordinates of
    each quad (N, 4, 2) (an affine-accurate stand-in for the homography over a small marker)."""
    flat = (_GRID_WEIGHTS @ quads).astype(np.float32).reshape(-1, 1, 2)  # (N * G, 1, 2)
    values = cv2.remap(gray, flat[..., 0], flat[..., 1], interpolation=cv2.INTER_LINEAR)
    return values.reshape(len(quads), -1).astype(np.float64)


def _ncc_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation of each row of ``a`` with the same row of ``b`` (0 where
    one is flat)."""
    x = a - a.mean(axis=1, keepdims=True)
    y = b - b.mean(axis=1, keepdims=True)
    norm = np.sqrt((x * x).sum(axis=1) * (y * y).sum(axis=1))
    return np.where(norm > 0, (x * y).sum(axis=1) / np.where(norm > 0, norm, 1.0), 0.0)
