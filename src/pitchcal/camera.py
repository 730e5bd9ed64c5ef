"""The SoccerNet camera: one frozen object for intrinsics, pose and lens distortion.

Pixel convention (used everywhere in pitchcal, as by the SoccerNet metric): a normalised annotation coordinate
(x, y) in [0, 1] is the pixel ``(x·(W−1), y·(H−1))``; pixel coordinates are continuous with x right and y down;
the principal point of a W x H camera is ``(W/2, H/2)`` (480, 270 at 960 x 540), the same in K, in every
reprojection error and in the JSON.

Camera model (the official ``camera.py``): ``Xc = R (X − C)``, ``x = Xc/Zc``, rational radial
(k1..k6) + tangential (p1, p2) + thin-prism (s1..s4) distortion, then ``u = fx x'' + cx``. ``R`` is
world→camera and is built from pan/tilt/roll as ``(Rz(pan) Rx(tilt) Rz(roll))ᵀ``. World frame: see
:mod:`pitchcal.pitch` (z down, cameras at z < 0).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pitchcal._io import atomic_write
from pitchcal.geometry.projection import camera_frame, distort, project_points
from pitchcal.geometry.rotations import nearest_rotation, opencv_rotation_matrix, opencv_rotation_vector

FloatArray = np.ndarray  # float64; shapes are given in docstrings
BoolArray = np.ndarray

JSON_KEYS = (
    "pan_degrees",
    "tilt_degrees",
    "roll_degrees",
    "position_meters",
    "x_focal_length",
    "y_focal_length",
    "principal_point",
    "radial_distortion",
    "tangential_distortion",
    "thin_prism_distortion",
)
_JSON_LENGTHS = {
    "position_meters": 3,
    "principal_point": 2,
    "radial_distortion": 6,
    "tangential_distortion": 2,
    "thin_prism_distortion": 4,
}


class CameraFormatError(ValueError):
    """A camera JSON that is missing keys, has wrong lengths or non-finite values."""


def rz(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_from_pan_tilt_roll(pan_deg: float, tilt_deg: float, roll_deg: float) -> FloatArray:
    """World->camera rotation ``(Rz(pan) Rx(tilt) Rz(roll))ᵀ`` (ZXZ intrinsic Euler angles, degrees)."""
    o = rz(math.radians(pan_deg)) @ rx(math.radians(tilt_deg)) @ rz(math.radians(roll_deg))
    return o.T


def pan_tilt_roll_from_rotation(rotation: FloatArray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_pan_tilt_roll`: the decomposition with the smaller |roll| (degrees)."""
    o = np.asarray(rotation, dtype=np.float64).T
    tilt = math.acos(max(-1.0, min(1.0, float(o[2, 2]))))
    best: tuple[float, float, float] | None = None
    for s in (1.0, -1.0):
        pan = math.atan2(s * o[0, 2], -s * o[1, 2])
        roll = math.atan2(s * o[2, 0], s * o[2, 1])
        cand = (math.degrees(pan), math.degrees(s * tilt), math.degrees(roll))
        if best is None or abs(cand[2]) < abs(best[2]):
            best = cand
    assert best is not None
    return best


def _zero_dist() -> FloatArray:
    return np.zeros(12)


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera in SoccerNet conventions.

    Attributes:
        fx, fy: focal lengths in pixels. cx, cy: principal point in pixels.
        rotation: (3, 3) world->camera rotation. position: (3,) camera centre, world metres (z < 0 above ground).
        distortion: (12,) ``[k1..k6, p1, p2, s1..s4]`` (SoccerNet JSON order: radial, tangential, thin prism).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    rotation: FloatArray
    position: FloatArray
    distortion: FloatArray = field(default_factory=_zero_dist)

    def __post_init__(self) -> None:
        r = np.array(self.rotation, dtype=np.float64).reshape(3, 3)
        c = np.array(self.position, dtype=np.float64).reshape(3)
        d = np.array(self.distortion, dtype=np.float64).reshape(12)
        for a in (r, c, d):
            a.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "position", c)
        object.__setattr__(self, "distortion", d)
        object.__setattr__(self, "_has_distortion", bool(np.any(d != 0.0)))  # cached: asked per projection
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))

    # ------------------------------------------------------------------ constructors and conversions
    @classmethod
    def from_pan_tilt_roll(
        cls,
        pan_deg: float,
        tilt_deg: float,
        roll_deg: float,
        position: npt.ArrayLike,
        focal: float,
        image_wh: tuple[int, int] = (960, 540),
        fy: float | None = None,
        distortion: npt.ArrayLike | None = None,
    ) -> Camera:
        return cls(
            fx=focal,
            fy=focal if fy is None else fy,
            cx=image_wh[0] / 2,
            cy=image_wh[1] / 2,
            rotation=rotation_from_pan_tilt_roll(pan_deg, tilt_deg, roll_deg),
            position=np.asarray(position, dtype=np.float64),
            distortion=_zero_dist() if distortion is None else np.asarray(distortion, dtype=np.float64),
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Camera:
        """Parse a SoccerNet camera dict; extra keys are ignored, the rotation is rebuilt from pan/tilt/roll.

        Raises:
            CameraFormatError: a missing key, a wrong array length or a non-finite value.
        """
        if not isinstance(d, Mapping):
            raise CameraFormatError(f"camera JSON must be an object, got {type(d).__name__}")
        fast = _fast_camera_values(d)
        if fast is not None:  # the common, well-formed case: one conversion, the same values
            return cls(
                fx=fast[6], fy=fast[7], cx=fast[8], cy=fast[9],
                rotation=rotation_from_pan_tilt_roll(fast[0], fast[1], fast[2]),
                position=fast[3:6], distortion=fast[10:22],
            )  # fmt: skip
        missing = [k for k in JSON_KEYS if k not in d]
        if missing:
            raise CameraFormatError(f"camera JSON misses key(s): {', '.join(missing)}")
        vals: dict[str, FloatArray] = {}
        for k in JSON_KEYS:
            try:
                v = np.asarray(d[k], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError) as e:
                raise CameraFormatError(f"camera JSON key {k!r} is not numeric: {e}") from None
            want = _JSON_LENGTHS.get(k, 1)
            if v.size != want:
                raise CameraFormatError(f"camera JSON key {k!r} has {v.size} values, expected {want}")
            if not np.all(np.isfinite(v)):
                raise CameraFormatError(f"camera JSON key {k!r} is not finite: {v.tolist()}")
            vals[k] = v
        dist = np.concatenate(
            [vals["radial_distortion"], vals["tangential_distortion"], vals["thin_prism_distortion"]]
        )
        return cls(
            fx=float(vals["x_focal_length"][0]),
            fy=float(vals["y_focal_length"][0]),
            cx=float(vals["principal_point"][0]),
            cy=float(vals["principal_point"][1]),
            rotation=rotation_from_pan_tilt_roll(
                float(vals["pan_degrees"][0]), float(vals["tilt_degrees"][0]), float(vals["roll_degrees"][0])
            ),
            position=vals["position_meters"],
            distortion=dist,
        )

    @classmethod
    def from_json(cls, path_or_text: str | Path) -> Camera:
        """Read ``camera_<id>.json`` (a path) or a JSON string."""
        if isinstance(path_or_text, Path) or not str(path_or_text).lstrip().startswith("{"):
            try:
                text = Path(path_or_text).read_text()
            except UnicodeDecodeError as e:  # a binary or corrupt file: a format error, like bad JSON
                raise CameraFormatError(f"not valid JSON (not UTF-8 text: {e.reason} at byte {e.start})") from None
        else:
            text = str(path_or_text)
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise CameraFormatError(f"not valid JSON: {e}") from None
        return cls.from_dict(d)

    def to_dict(self, **extra: Any) -> dict[str, Any]:
        """The SoccerNet camera dict (plus any extra keys, e.g. ``homography`` or ``confidence``)."""
        pan, tilt, roll = pan_tilt_roll_from_rotation(self.rotation)
        d: dict[str, Any] = {
            "pan_degrees": pan,
            "tilt_degrees": tilt,
            "roll_degrees": roll,
            "position_meters": self.position.tolist(),
            "x_focal_length": self.fx,
            "y_focal_length": self.fy,
            "principal_point": [self.cx, self.cy],
            "radial_distortion": self.distortion[:6].tolist(),
            "tangential_distortion": self.distortion[6:8].tolist(),
            "thin_prism_distortion": self.distortion[8:12].tolist(),
        }
        d.update(extra)
        return d

    def to_json(self, path: str | Path | None = None, **extra: Any) -> str:
        """Serialise; with ``path``, write it atomically (temp file + rename)."""
        text = json.dumps(self.to_dict(**extra))
        if path is not None:
            atomic_write(path, text)
        return text

    @classmethod
    def from_opencv(
        cls,
        rvec: npt.ArrayLike,
        tvec: npt.ArrayLike,
        camera_matrix: npt.ArrayLike,
        dist: npt.ArrayLike | None = None,
    ) -> Camera:
        """From OpenCV extrinsics (world->camera ``rvec, tvec``), K and distortion (4 to 14 coefficients)."""
        r = opencv_rotation_matrix(rvec)
        t = np.asarray(tvec, dtype=np.float64).reshape(3)
        km = np.asarray(camera_matrix, dtype=np.float64)
        return cls(
            fx=km[0, 0],
            fy=km[1, 1],
            cx=km[0, 2],
            cy=km[1, 2],
            rotation=r,
            position=-r.T @ t,
            distortion=opencv_to_soccernet_distortion(dist),
        )

    def to_opencv(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(rvec (3,), tvec (3,), K (3, 3), dist (12,))`` in OpenCV's layout ``(k1,k2,p1,p2,k3..k6,s1..s4)``."""
        return opencv_rotation_vector(self.rotation), self.tvec, self.K, soccernet_to_opencv_distortion(self.distortion)

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> FloatArray:  # noqa: N802 - the standard name
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def tvec(self) -> FloatArray:
        """World->camera translation ``t = −R C``."""
        return -self.rotation @ self.position

    @property
    def pan_tilt_roll(self) -> tuple[float, float, float]:
        return pan_tilt_roll_from_rotation(self.rotation)

    @property
    def image_wh(self) -> tuple[int, int]:
        """The image size implied by the principal point (``2·cx, 2·cy``), as the official kit infers it."""
        return round(2 * self.cx), round(2 * self.cy)

    @property
    def has_distortion(self) -> bool:
        return bool(self.__dict__["_has_distortion"])

    @property
    def optical_axis(self) -> FloatArray:
        """Viewing direction in world coordinates."""
        return self.rotation[2].copy()

    def homography(self) -> FloatArray:
        """``img_H_pitch``: ground plane (X, Y, 1) -> undistorted pixels, ``K [r1 r2 t]``."""
        h = self.K @ np.column_stack([self.rotation[:, 0], self.rotation[:, 1], self.tvec])
        return h / h[2, 2] if abs(h[2, 2]) > 1e-12 else h

    def with_distortion(self, distortion: npt.ArrayLike) -> Camera:
        return replace(self, distortion=np.asarray(distortion, dtype=np.float64))

    def rescaled(self, image_wh: tuple[int, int], from_wh: tuple[int, int] | None = None) -> Camera:
        """The same camera for another image resolution (intrinsics scaled; the pose and distortion unchanged)."""
        fw, fh = from_wh if from_wh is not None else (2 * self.cx, 2 * self.cy)
        sx, sy = image_wh[0] / fw, image_wh[1] / fh
        return replace(self, fx=self.fx * sx, fy=self.fy * sy, cx=self.cx * sx, cy=self.cy * sy)

    # ------------------------------------------------------------------ projection
    def world_to_camera(self, points: npt.ArrayLike) -> FloatArray:
        """(N, 3) world points -> (N, 3) camera-frame points."""
        return camera_frame(_as_points(points, 3), self.rotation, self.position)[0]

    def distort_normalised(self, xy: FloatArray) -> FloatArray:
        """(N, 2) ideal normalised coordinates -> distorted ones (rational + tangential + thin prism)."""
        return distort_normalised(xy, self.distortion)

    def undistort_normalised(self, xy_d: FloatArray, iterations: int = 50, tol: float = 1e-12) -> FloatArray:
        """Invert :meth:`distort_normalised` by Gauss-Newton iterations (vectorised)."""
        return undistort_normalised(xy_d, self.distortion, iterations=iterations, tol=tol)

    def project(self, points: npt.ArrayLike, distort: bool = True) -> tuple[FloatArray, BoolArray]:
        """Project world points (:func:`pitchcal.geometry.projection.project_points` for this one camera).

        Args:
            points: (N, 3) world metres.
            distort: apply the lens distortion (the metric always does).

        Returns:
            ``(uv, in_front)``: (N, 2) pixels (NaN behind the camera) and (N,) bool, depth > ``pitchcal.geometry.projection.BEHIND_EPS``.
        """
        uv, in_front = project_points(
            _as_points(points, 3),
            self.rotation[None],
            self.position[None],
            np.array([[self.fx, self.fy]]),
            np.array([self.cx, self.cy]),
            self.distortion[None] if distort and self.has_distortion else None,
        )
        return uv[0], in_front[0]

    def pitch_to_image(self, points: npt.ArrayLike) -> FloatArray:
        """(N, 2) ground points (z = 0) or (N, 3) world points -> (N, 2) pixels (NaN behind the camera)."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 2 and p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(len(p))])
        uv, _ = self.project(p)
        return uv

    def pixel_rays(self, pixels: npt.ArrayLike) -> FloatArray:
        """(N, 2) pixels -> (N, 3) unit viewing rays in world coordinates (distortion removed)."""
        uv = _as_points(pixels, 2)
        xy_d = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        xy = undistort_normalised(xy_d, self.distortion) if self.has_distortion else xy_d
        rays_c = np.column_stack([xy, np.ones(len(xy))])
        rays_w = rays_c @ self.rotation  # R^T applied to each row
        return rays_w / np.linalg.norm(rays_w, axis=1, keepdims=True)

    def image_to_pitch(self, pixels: npt.ArrayLike, z: float | npt.ArrayLike = 0.0) -> FloatArray:
        """Back-project pixels onto the plane z = h (0 = the ground; a player's head is about z = −1.8).

        Args:
            pixels: (N, 2) image pixels. z: plane height(s) in world z (negative above the ground), scalar or (N,).

        Returns:
            (N, 3) world points; NaN where the ray does not reach the plane in front of the camera
            (above the horizon).
        """
        rays = self.pixel_rays(pixels)
        h = np.broadcast_to(np.asarray(z, dtype=np.float64), (len(rays),))
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (h - self.position[2]) / rays[:, 2]
        out = self.position + lam[:, None] * rays
        out[~(lam > 0)] = np.nan
        if self.has_distortion:
            # pixels outside the range of the distortion map have no inverse, and those whose only inverse lies
            # beyond the radius where the radial map folds back are not seen through a real lens: NaN
            uv = _as_points(pixels, 2)
            xy_d = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
            pc = self.world_to_camera(out)
            with np.errstate(divide="ignore", invalid="ignore"):
                xy = pc[:, :2] / pc[:, 2:3]
                back = distort_normalised(xy, self.distortion)
            bad = ~(np.linalg.norm(back - xy_d, axis=1) < 1e-6)
            bad |= ~(np.linalg.norm(xy, axis=1) < distortion_fold_radius(self.distortion))
            out[bad] = np.nan
        return out

    def reprojection_errors(self, world: npt.ArrayLike, pixels: npt.ArrayLike) -> FloatArray:
        """(N,) pixel distances between projected world points and observed pixels (inf behind the camera)."""
        uv, ok = self.project(world)
        err = np.linalg.norm(uv - _as_points(pixels, 2), axis=1)
        err[~ok] = np.inf
        return err

    # ------------------------------------------------------------------ from a homography
    @classmethod
    def from_homography(
        cls, img_H_pitch: npt.ArrayLike, image_wh: tuple[int, int] = (960, 540)
    ) -> Camera | None:  # noqa: N803
        """A pinhole camera from a ground-plane homography (the official kit's method), or None if degenerate.

        Zero skew, square pixels and the principal point fixed at the image centre; the focal length from the
        image of the absolute conic (Hartley & Zisserman, Alg. 8.2), then ``R, t`` from ``K⁻¹H``.
        """
        h = np.asarray(img_H_pitch, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            return None
        cx, cy = image_wh[0] / 2, image_wh[1] / 2
        f = focal_from_homography(h, (cx, cy))
        if f is None:
            return None
        km = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        hp = np.linalg.solve(km, h)
        n1, n2 = np.linalg.norm(hp[:, 0]), np.linalg.norm(hp[:, 1])
        if n1 < 1e-12 or n2 < 1e-12:
            return None
        lam = 1.0 / math.sqrt(n1 * n2)
        r1, r2 = hp[:, 0] / n1, hp[:, 1] / n2
        t = hp[:, 2] * lam
        # the ground must be in front of the camera: flip the overall sign if needed
        if t[2] < 0:
            r1, r2, t = -r1, -r2, -t
        r = nearest_rotation(np.column_stack([r1, r2, np.cross(r1, r2)]))
        return cls(fx=f, fy=f, cx=cx, cy=cy, rotation=r, position=-r.T @ t)


_SCALAR_KEYS = ("pan_degrees", "tilt_degrees", "roll_degrees")
_FAST_ORDER = ("position_meters", "x_focal_length", "y_focal_length", "principal_point", "radial_distortion",
               "tangential_distortion", "thin_prism_distortion")  # fmt: skip


def _fast_camera_values(d: Mapping[str, Any]) -> FloatArray | None:
    """The 22 numbers of a well-formed camera dict in one conversion, or None (then the validating path runs).

    Order: pan, tilt, roll, position (3), fx, fy, cx, cy, radial (6), tangential (2), thin prism (4).
    """
    try:
        vals = [d[k] for k in _SCALAR_KEYS]
        for k in _FAST_ORDER:
            v = d[k]
            if isinstance(v, list):
                if len(v) != _JSON_LENGTHS.get(k, 1):
                    return None
                vals.extend(v)
            else:
                vals.append(v)
        if not {type(v) for v in vals} <= {float, int}:
            return None
        arr = np.array(vals, dtype=np.float64)
    except (KeyError, TypeError, ValueError, OverflowError):
        return None
    if arr.shape != (22,) or not np.isfinite(arr).all():
        return None
    return arr


def focal_from_homography(h: FloatArray, principal_point: tuple[float, float]) -> float | None:
    """Focal length (px) from a plane homography with square pixels and a known principal point.

    With ``K = [[f,0,cx],[0,f,cy],[0,0,1]]`` the orthonormality of ``r1, r2`` gives two equations in
    ``w = 1/f²``; solved in least squares. None when no positive solution exists.
    """
    cx, cy = principal_point
    t = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    g = t @ h  # centred homography: K' = diag(f, f, 1)
    h1, h2 = g[:, 0], g[:, 1]
    # h1^T W h2 = 0 and h1^T W h1 = h2^T W h2 with W = diag(w, w, 1)
    a = np.array([h1[0] * h2[0] + h1[1] * h2[1], (h1[0] ** 2 + h1[1] ** 2) - (h2[0] ** 2 + h2[1] ** 2)])
    b = -np.array([h1[2] * h2[2], h1[2] ** 2 - h2[2] ** 2])
    denom = float(a @ a)
    if denom < 1e-30:
        return None
    w = float(a @ b) / denom
    if not np.isfinite(w) or w <= 0:
        return None
    return 1.0 / math.sqrt(w)


# ---------------------------------------------------------------------- distortion helpers
def distort_normalised(xy: FloatArray, dist: FloatArray) -> FloatArray:
    """(N, 2) ideal normalised coordinates -> distorted, (12,) SoccerNet layout ``[k1..k6, p1, p2, s1..s4]``."""
    return distort(xy, dist)


def distortion_fold_radius(dist: FloatArray) -> float:
    """The smallest ideal normalised radius where the radial map ``r -> r·f(r)`` stops increasing.

    Beyond it a polynomial lens model folds back (points far outside the view land inside the image), so no real
    lens shows them. Scanned on a geometric grid up to r = 1e4; ``inf`` when the map increases up to there.
    """
    k1, k2, k3, k4, k5, k6 = (float(v) for v in np.asarray(dist, dtype=np.float64)[:6])
    if k1 == k2 == k3 == k4 == k5 == k6 == 0.0:
        return math.inf
    r = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 6001)])
    r2 = r * r
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        g = r * (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
    bad = np.flatnonzero(~(np.diff(g) > 0))
    return float(r[bad[0]]) if len(bad) else math.inf


def undistort_normalised(
    xy_d: FloatArray, dist: FloatArray, iterations: int = 50, tol: float = 1e-12
) -> FloatArray:
    """Invert the distortion by Newton iterations with a numerical Jacobian, vectorised over points."""
    xy_d = np.asarray(xy_d, dtype=np.float64)
    xy = xy_d.copy()
    eps = 1e-7
    for _ in range(iterations):
        f0 = distort_normalised(xy, dist)
        res = f0 - xy_d
        if np.nanmax(np.abs(res), initial=0.0) < tol:
            break
        jx = (distort_normalised(xy + [eps, 0.0], dist) - f0) / eps
        jy = (distort_normalised(xy + [0.0, eps], dist) - f0) / eps
        a, b, c, d = jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]
        det = a * d - b * c
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (d * res[:, 0] - b * res[:, 1]) / det
            dy = (-c * res[:, 0] + a * res[:, 1]) / det
        step = np.column_stack([dx, dy])
        step[~np.isfinite(step)] = 0.0
        xy = xy - step
    return xy


def opencv_to_soccernet_distortion(dist: npt.ArrayLike | None) -> FloatArray:
    """OpenCV ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4]]])`` -> SoccerNet ``[k1..k6, p1, p2, s1..s4]``."""
    out = np.zeros(12)
    if dist is None:
        return out
    d = np.zeros(14)
    v = np.asarray(dist, dtype=np.float64).reshape(-1)
    if v.size not in (0, 4, 5, 8, 12, 14):
        raise ValueError(f"OpenCV distortion must have 4, 5, 8, 12 or 14 coefficients, got {v.size}")
    if v.size == 14 and np.any(v[12:] != 0):
        raise ValueError("tilted-sensor coefficients (tauX, tauY) are not part of the SoccerNet model")
    d[: v.size] = v
    out[0], out[1], out[2], out[3], out[4], out[5] = d[0], d[1], d[4], d[5], d[6], d[7]
    out[6], out[7] = d[2], d[3]
    out[8:12] = d[8:12]
    return out


def soccernet_to_opencv_distortion(dist: npt.ArrayLike) -> FloatArray:
    """SoccerNet ``[k1..k6, p1, p2, s1..s4]`` -> OpenCV's 12-coefficient ``(k1,k2,p1,p2,k3,k4,k5,k6,s1..s4)``."""
    d = np.asarray(dist, dtype=np.float64).reshape(12)
    return np.array([d[0], d[1], d[6], d[7], d[2], d[3], d[4], d[5], d[8], d[9], d[10], d[11]])


def _as_points(points: npt.ArrayLike, dim: int) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == dim:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"expected points of shape (N, {dim}), got {p.shape}")
    return p
