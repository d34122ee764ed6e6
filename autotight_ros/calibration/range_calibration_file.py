"""Per-anchor UWB range calibration file: bias and sigma per anchor, validated at load.

Written by ``autotight-calibrate BAG --node range`` and read by the range node (parameter
``calibration_file``). Format (YAML, ``yaml.safe_load``, at most ``MAX_FILE_BYTES``)::

    format: autotight_range_calibration
    version: 1
    default_sigma_m: 0.08          # anchors absent from ``anchors`` (optional, > 0)
    position_sigma_m: 0.045        # position-level error floor (optional, > 0; see below)
    tag_height_m: 2.13             # declared tag height [m, map frame] (optional, with ...)
    tag_height_sigma_m: 0.05       # ... its std (> 0); both or neither
    anchors:
      - {id: 4, bias_m: 0.031, sigma_m: 0.07}
      - {id: 5, bias_m: -0.012, sigma_m: 0.09}

Applied per range before solving: ``r' = r - bias_m`` and sigma ``sigma_m`` (the model of the
calibration, ``calibration/range_noise.py``: ``r = |x - a| + b_a + N(0, sigma_a^2)``). Every value
is checked: integer ids >= 0 without repeats, finite numbers, ``0 < sigma_m <= MAX_SIGMA_M``,
``|bias_m| <= MAX_ABS_BIAS_M``; anything else raises :class:`CalibrationFileError` naming the entry.

``position_sigma_m`` (optional): the sigma of a position-level error that no range residual shows
(anchor survey, antenna phase centres, the frame of the map): the node adds
``position_sigma_m^2 I`` to the covariance of every fix (``RobustRangeConfig.position_sigma_m``).
``autotight-calibrate`` estimates it when the bag carries a ground-truth tag position
(``calibration/range_position_floor.py``).

``tag_height_m`` / ``tag_height_sigma_m`` (optional, both or neither): a tag carried at a known
height (a ground robot); the node then solves the height-constrained d = 2 certified fix
(``estimators/range_height.py``). ``autotight-calibrate --tag-height`` writes them from the
ground-truth tag heights of the calibration run (median, and the std floored at 0.05 m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autotight_ros.atomic_io import write_text_atomic
from autotight_ros.errors import AutotightError

FORMAT = "autotight_range_calibration"
VERSION = 1
MAX_FILE_BYTES = 1 << 20
MAX_ANCHORS = 10_000
MAX_ABS_BIAS_M = 5.0
MAX_SIGMA_M = 10.0


class CalibrationFileError(AutotightError, ValueError):
    """A range calibration file is unreadable or invalid; the message names the file and entry."""


@dataclass(frozen=True)
class RangeCalibration:
    """Per-anchor bias [m] and sigma [m]; ``default_sigma`` for anchors not listed (None: keep
    the sigma the range message or the node gives)."""

    bias: Mapping[int, float] = field(default_factory=dict)
    sigma: Mapping[int, float] = field(default_factory=dict)
    default_sigma: float | None = None
    source: str = ""
    position_sigma: float | None = None  # position-level error floor [m] (module docstring)
    tag_height: float | None = None  # declared tag height [m] (module docstring)
    tag_height_sigma: float | None = None

    def apply(self, anchor_ids, ranges, sigmas) -> tuple[np.ndarray, np.ndarray]:
        """(ranges - bias, per-anchor sigmas); unknown anchors keep their range and the given
        sigma (or ``default_sigma`` when set)."""
        ids = np.asarray(anchor_ids).reshape(-1).astype(np.int64)
        r = np.asarray(ranges, dtype=float).reshape(-1).copy()
        s = np.asarray(sigmas, dtype=float).reshape(-1).copy()
        for k, a in enumerate(ids.tolist()):
            r[k] -= self.bias.get(a, 0.0)
            if a in self.sigma:
                s[k] = self.sigma[a]
            elif self.default_sigma is not None:
                s[k] = self.default_sigma
        return r, s

    def to_data(self) -> dict[str, Any]:
        ids = sorted(set(self.bias) | set(self.sigma))
        data: dict[str, Any] = {"format": FORMAT, "version": VERSION}
        if self.default_sigma is not None:
            data["default_sigma_m"] = float(self.default_sigma)
        if self.position_sigma is not None:
            data["position_sigma_m"] = float(self.position_sigma)
        if self.tag_height is not None and self.tag_height_sigma is not None:
            data["tag_height_m"] = float(self.tag_height)
            data["tag_height_sigma_m"] = float(self.tag_height_sigma)
        data["anchors"] = [
            {
                "id": int(a),
                "bias_m": float(self.bias.get(a, 0.0)),
                "sigma_m": float(self.sigma.get(a, self.default_sigma or 0.1)),
            }
            for a in ids
        ]
        return data


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationFileError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CalibrationFileError(f"{where}: not finite ({value!r})")
    return v


def _sigma(value: Any, where: str) -> float:
    v = _number(value, where)
    if not 0.0 < v <= MAX_SIGMA_M:
        raise CalibrationFileError(f"{where}: sigma must be in (0, {MAX_SIGMA_M:g}] m, got {v:g}")
    return v


def calibration_from_data(data: Any, source: str = "<data>") -> RangeCalibration:
    """Validated :class:`RangeCalibration` of parsed YAML ``data`` (module docstring)."""
    if not isinstance(data, dict):
        raise CalibrationFileError(f"{source}: top level must be a mapping")
    unknown = set(data) - {
        "format",
        "version",
        "default_sigma_m",
        "position_sigma_m",
        "tag_height_m",
        "tag_height_sigma_m",
        "anchors",
    }
    if unknown:
        raise CalibrationFileError(f"{source}: unknown keys {sorted(map(str, unknown))}")
    if data.get("format") != FORMAT:
        raise CalibrationFileError(
            f"{source}: 'format' must be {FORMAT!r}, got {data.get('format')!r}"
        )
    if data.get("version") != VERSION:
        raise CalibrationFileError(f"{source}: unsupported version {data.get('version')!r}")
    default = (
        None
        if data.get("default_sigma_m") is None
        else _sigma(data["default_sigma_m"], f"{source}: default_sigma_m")
    )
    floor = (
        None
        if data.get("position_sigma_m") is None
        else _sigma(data["position_sigma_m"], f"{source}: position_sigma_m")
    )
    height, height_sigma = _tag_height(data, source)
    entries = data.get("anchors")
    if not isinstance(entries, list) or not entries:
        raise CalibrationFileError(f"{source}: 'anchors' must be a non-empty list")
    if len(entries) > MAX_ANCHORS:
        raise CalibrationFileError(f"{source}: more than {MAX_ANCHORS} anchors")
    bias: dict[int, float] = {}
    sigma: dict[int, float] = {}
    for k, e in enumerate(entries):
        where = f"{source}: anchors[{k}]"
        if not isinstance(e, dict) or set(e) - {"id", "bias_m", "sigma_m"} or "id" not in e:
            raise CalibrationFileError(f"{where}: expected {{id, bias_m, sigma_m}}, got {e!r}")
        a = e["id"]
        if isinstance(a, bool) or not isinstance(a, int) or a < 0:
            raise CalibrationFileError(f"{where}: id must be an integer >= 0, got {a!r}")
        if a in bias:
            raise CalibrationFileError(f"{where}: anchor {a} listed twice")
        b = _number(e.get("bias_m", 0.0), f"{where} (anchor {a}) bias_m")
        if abs(b) > MAX_ABS_BIAS_M:
            raise CalibrationFileError(
                f"{where} (anchor {a}): |bias_m| {abs(b):g} > {MAX_ABS_BIAS_M:g} m"
            )
        bias[a] = b
        if "sigma_m" in e:
            sigma[a] = _sigma(e["sigma_m"], f"{where} (anchor {a}) sigma_m")
    return RangeCalibration(
        bias=bias,
        sigma=sigma,
        default_sigma=default,
        source=source,
        position_sigma=floor,
        tag_height=height,
        tag_height_sigma=height_sigma,
    )


#: the declared tag height must lie within this many metres of the map origin
MAX_ABS_TAG_HEIGHT_M = 1e4


def _tag_height(data: dict, source: str) -> tuple[float | None, float | None]:
    """(tag_height_m, tag_height_sigma_m) of the file, both or neither, validated."""
    z, s = data.get("tag_height_m"), data.get("tag_height_sigma_m")
    if z is None and s is None:
        return None, None
    if z is None or s is None:
        raise CalibrationFileError(
            f"{source}: tag_height_m and tag_height_sigma_m go together (got one of them)"
        )
    zv = _number(z, f"{source}: tag_height_m")
    if abs(zv) > MAX_ABS_TAG_HEIGHT_M:
        raise CalibrationFileError(f"{source}: |tag_height_m| {abs(zv):g} > 1e4 m")
    return zv, _sigma(s, f"{source}: tag_height_sigma_m")


def load_range_calibration(path) -> RangeCalibration:
    """Read and validate a calibration file (size cap, ``yaml.safe_load``)."""
    import yaml

    p = Path(path).expanduser()
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise CalibrationFileError(f"{p}: {size} bytes > {MAX_FILE_BYTES} (not a calibration)")
        with p.open("rb") as fh:
            text = fh.read(MAX_FILE_BYTES + 1).decode("utf-8")
        data = yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise CalibrationFileError(f"cannot read range calibration {p}: {err}") from err
    return calibration_from_data(data, str(p))


def write_range_calibration(path, calibration: RangeCalibration) -> Path:
    """Write ``calibration`` in the module's format (atomic) and return the path."""
    import yaml

    p = Path(path)
    text = "# autotight-calibrate --node range: r' = r - bias_m, sigma sigma_m per anchor\n"
    text += yaml.safe_dump(calibration.to_data(), sort_keys=False)
    calibration_from_data(yaml.safe_load(text), str(p))  # never write what cannot be read
    p.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(p, text)
    return p
