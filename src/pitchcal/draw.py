"""Drawings for people: the projected pitch on a frame, and minimaps (a top view of the pitch).

Pure numpy/OpenCV. Images are (H, W, 3) uint8 BGR (OpenCV order). The minimap's frame is the pitch frame of
:mod:`pitchcal.pitch` seen from above: pitch x to the right, pitch y downwards (the bottom touch line, y = +34,
on the main camera's side, is at the bottom of the diagram), so a broadcast frame and its minimap read the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera, distortion_fold_radius, undistort_normalised
from pitchcal.geometry.projection import camera_frame
from pitchcal.pitch import SOCCERNET_PITCH, Marking, Pitch

FloatArray = np.ndarray
Color = tuple[int, int, int]

GOAL_MARKINGS = frozenset(
    {
        Marking.GOAL_LEFT_CROSSBAR,
        Marking.GOAL_LEFT_POST_LEFT,
        Marking.GOAL_LEFT_POST_RIGHT,
        Marking.GOAL_RIGHT_CROSSBAR,
        Marking.GOAL_RIGHT_POST_LEFT,
        Marking.GOAL_RIGHT_POST_RIGHT,
    }
)

# Colours (BGR) of the teams / point groups in a minimap; cycles when there are more groups.
PALETTE: tuple[Color, ...] = (
    (60, 60, 230),
    (230, 160, 40),
    (40, 220, 240),
    (230, 230, 230),
    (200, 80, 200),
    (60, 200, 60),
    (30, 30, 30),
)


# ---------------------------------------------------------------------------------------------- overlays
def valid_view_mask(
    camera: Camera, world: FloatArray, image_wh: tuple[int, int], slack: float = 1.5
) -> npt.NDArray[np.bool_]:
    """Which world points a real lens could show: in front of the camera and not folded in by the distortion.

    A polynomial distortion model is not monotonic far outside the field of view, so points far outside the
    image can land inside it ("fold in"). A point is kept when its ideal (undistorted) normalised radius is
    below the first radius where the radial distortion stops increasing, and at most ``slack`` times the radius
    of the image corners after undistortion.

    Args:
        camera: the camera. world: (N, 3) world metres. image_wh: (W, H) pixels.

    Returns:
        (N,) bool.
    """
    pc, front = camera_frame(np.asarray(world, dtype=np.float64).reshape(-1, 3), camera.rotation, camera.position)
    if not camera.has_distortion:
        return front
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = pc[:, :2] / pc[:, 2:3]
    r = np.linalg.norm(xy, axis=1)
    rim = _rim_radius(camera, image_wh)
    return front & (r <= min(rim * slack, distortion_fold_radius(camera.distortion)))


def _rim_radius(camera: Camera, image_wh: tuple[int, int]) -> float:
    w, h = image_wh
    border = np.array(
        [[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [w / 2, 0], [0, h / 2]], dtype=np.float64
    )
    xy_d = np.column_stack([(border[:, 0] - camera.cx) / camera.fx, (border[:, 1] - camera.cy) / camera.fy])
    xy = undistort_normalised(xy_d, camera.distortion) if camera.has_distortion else xy_d
    r = np.linalg.norm(xy, axis=1)
    return float(np.nanmax(r)) if np.isfinite(r).any() else float(np.linalg.norm(xy_d, axis=1).max())


def projected_pitch(
    camera: Camera,
    image_wh: tuple[int, int],
    pitch: Pitch = SOCCERNET_PITCH,
    step_m: float = 0.25,
) -> dict[Marking, list[FloatArray]]:
    """The pitch markings in the image, distortion included, as drawable pieces.

    Unlike :func:`pitchcal.polylines.project_polylines` (the metric's rules, sparse samples) this samples densely,
    cuts each marking where it passes behind the camera, folds in through the distortion or leaves a generous
    box around the image, so curves stay curved and nothing wraps round.

    Returns:
        marking -> list of (N, 2) float64 pixel polylines (N >= 2); markings out of view are absent.
    """
    w, h = image_wh
    box = 2.0 * max(w, h)
    out: dict[Marking, list[FloatArray]] = {}
    for marking, pts in pitch.dense_polylines(step_m).items():
        uv, _ = camera.project(pts)
        ok = valid_view_mask(camera, pts, image_wh) & np.all(np.isfinite(uv), axis=1)
        ok &= (uv[:, 0] > -box) & (uv[:, 0] < w + box) & (uv[:, 1] > -box) & (uv[:, 1] < h + box)
        pieces = [uv[a:b] for a, b in _runs(ok) if b - a >= 2]
        inside = [p for p in pieces if _touches_image(p, w, h)]
        if inside:
            out[marking] = inside
    return out


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Start/stop indices of the runs of True in a 1-D mask."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _touches_image(poly: FloatArray, w: int, h: int) -> bool:
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return bool(hi[0] >= 0 and lo[0] < w and hi[1] >= 0 and lo[1] < h)


def draw_pitch_overlay(
    image: np.ndarray,
    camera: Camera,
    color: Color = (0, 255, 255),
    goal_color: Color = (255, 0, 255),
    thickness: int = 2,
    pitch: Pitch = SOCCERNET_PITCH,
) -> np.ndarray:
    """The frame with the camera's projected pitch markings drawn on it (a copy; the input is not changed).

    Args:
        image: (H, W, 3) uint8 BGR frame, in the camera's pixels (rescale the camera first if needed).
        camera: the camera. color / goal_color: BGR of ground markings / goal frames.

    Returns:
        (H, W, 3) uint8 BGR.
    """
    img = _as_bgr(image).copy()
    h, w = img.shape[:2]
    shift = 4  # sub-pixel drawing
    for marking, pieces in projected_pitch(camera, (w, h), pitch).items():
        col = goal_color if marking in GOAL_MARKINGS else color
        polys = [np.round(p * (1 << shift)).astype(np.int32) for p in pieces]
        cv2.polylines(img, polys, False, col, thickness, cv2.LINE_AA, shift)
    return img


def draw_keypoints(
    image: np.ndarray,
    keypoints: npt.ArrayLike,
    color: Color = (0, 0, 255),
    radius: int = 4,
    labels: bool = False,
) -> np.ndarray:
    """The frame with keypoints (57 or any N, as (N, 2) or (N, 3) x, y, confidence px; NaN = missing) drawn."""
    img = _as_bgr(image).copy()
    kp = np.asarray(keypoints, dtype=np.float64).reshape(-1, np.shape(keypoints)[-1])
    for i, row in enumerate(kp):
        if not np.all(np.isfinite(row[:2])):
            continue
        c = (int(round(row[0])), int(round(row[1])))
        cv2.circle(img, c, radius, color, -1, cv2.LINE_AA)
        if labels:
            cv2.putText(
                img, str(i), (c[0] + 5, c[1] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, color, 1, cv2.LINE_AA
            )
    return img


def draw_caption(image: np.ndarray, text: str, color: Color = (255, 255, 255)) -> np.ndarray:
    """The frame with one line of text on a dark band at the top-left (a copy)."""
    img = _as_bgr(image).copy()
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.55, 1)
    cv2.rectangle(img, (0, 0), (tw + 12, th + base + 10), (0, 0, 0), -1)
    cv2.putText(img, text, (6, th + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.55, color, 1, cv2.LINE_AA)
    return img


def _as_bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    if img.shape[2] == 4:
        img = img[:, :, :3]
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


# ---------------------------------------------------------------------------------------------- minimaps
@dataclass(frozen=True)
class MinimapStyle:
    """How a minimap looks: scale (pixels per metre), margin around the pitch (metres) and colours (BGR)."""

    px_per_m: float = 8.0
    margin_m: float = 6.0
    grass: Color = (40, 110, 40)
    lines: Color = (235, 235, 235)
    view_fill: Color = (0, 220, 255)
    view_alpha: float = 0.30
    camera_color: Color = (0, 0, 255)
    point_radius_px: int = 5


class Minimap:
    """A top view of the pitch; converts pitch metres to diagram pixels and draws on a copy of the diagram.

    Args:
        pitch: the pitch model. style: the look.
    """

    def __init__(self, pitch: Pitch = SOCCERNET_PITCH, style: MinimapStyle = MinimapStyle()) -> None:
        self.pitch = pitch
        self.style = style
        s, m = style.px_per_m, style.margin_m
        self.size_wh = (int(round((pitch.length + 2 * m) * s)), int(round((pitch.width + 2 * m) * s)))
        self._base = self._draw_base()

    def to_px(self, xy_m: npt.ArrayLike) -> FloatArray:
        """(N, 2) pitch metres (x, y) -> (N, 2) diagram pixels."""
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        s, m = self.style.px_per_m, self.style.margin_m
        return np.column_stack(
            [(p[:, 0] + self.pitch.length / 2 + m) * s, (p[:, 1] + self.pitch.width / 2 + m) * s]
        )

    def _poly(self, img: np.ndarray, xy_m: FloatArray, color: Color, thickness: int, closed=False) -> None:
        shift = 4
        p = np.round(self.to_px(xy_m) * (1 << shift)).astype(np.int32)
        cv2.polylines(img, [p], closed, color, thickness, cv2.LINE_AA, shift)

    def _draw_base(self) -> np.ndarray:
        w, h = self.size_wh
        st = self.style
        img = np.empty((h, w, 3), dtype=np.uint8)
        img[:] = st.grass
        # mowing stripes, as on a real pitch
        stripe = self.pitch.length / 18
        for k in range(0, 18, 2):
            x0 = -self.pitch.length / 2 + k * stripe
            a = self.to_px([[x0, -self.pitch.width / 2], [x0 + stripe, self.pitch.width / 2]]).astype(int)
            cv2.rectangle(img, tuple(a[0]), tuple(a[1]), tuple(int(c * 1.12) for c in st.grass), -1)
        for marking, pts in self.pitch.dense_polylines(0.5).items():
            if marking in GOAL_MARKINGS:
                continue
            self._poly(img, pts[:, :2], st.lines, 2)
        # goals: a small box behind each goal line
        gy, depth = self.pitch.goal_width / 2, 2.0
        for sign in (-1.0, 1.0):
            x = sign * self.pitch.length / 2
            box = np.array([[x, -gy], [x + sign * depth, -gy], [x + sign * depth, gy], [x, gy]])
            self._poly(img, box, st.lines, 2)
        for c in ((0.0, 0.0), (-(self.pitch.length / 2 - 11.0), 0.0), (self.pitch.length / 2 - 11.0, 0.0)):
            q = self.to_px([c])[0]
            cv2.circle(img, (int(round(q[0])), int(round(q[1]))), 3, st.lines, -1, cv2.LINE_AA)
        return img

    def blank(self) -> np.ndarray:
        """(H, W, 3) uint8 BGR copy of the empty diagram."""
        return self._base.copy()

    def draw(
        self,
        camera: Camera | None = None,
        points_m: npt.ArrayLike | None = None,
        groups: Sequence[object] | None = None,
        labels: Sequence[str] | None = None,
        image_wh: tuple[int, int] | None = None,
        caption: str | None = None,
    ) -> np.ndarray:
        """The diagram with the camera's view footprint and/or points.

        Args:
            camera: draw its ground footprint (the image's border back-projected on the ground, to the horizon
                or the diagram's edge) and its position. points_m: (N, 2) pitch metres (NaN rows skipped), e.g. players.
            groups: (N,) any hashable per point (team, id); each distinct value gets a colour of :data:`PALETTE`.
            labels: (N,) short texts drawn next to the points. image_wh: the camera's image size (default from
                its principal point). caption: a line of text in the top-left corner.

        Returns:
            (H, W, 3) uint8 BGR.
        """
        img = self.blank()
        st = self.style
        if camera is not None:
            hl, hw, m = self.pitch.length / 2, self.pitch.width / 2, st.margin_m
            poly = view_footprint(camera, image_wh or camera.image_wh, 48, 1e4, (-hl - m, -hw - m, hl + m, hw + m))
            if poly is not None and len(poly) >= 3:
                layer = img.copy()
                p = np.round(self.to_px(poly)).astype(np.int32)
                cv2.fillPoly(layer, [p], st.view_fill, cv2.LINE_AA)
                img = cv2.addWeighted(layer, st.view_alpha, img, 1 - st.view_alpha, 0)
                cv2.polylines(img, [p], True, st.view_fill, 1, cv2.LINE_AA)
            c = self.to_px([camera.position[:2]])[0]
            wh = np.array(self.size_wh) - 1
            cc = np.clip(c, 0, wh)
            cv2.circle(img, (int(round(cc[0])), int(round(cc[1]))), 6, st.camera_color, -1, cv2.LINE_AA)
        if points_m is not None:
            pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
            colours = _group_colours(groups, len(pts))
            px = self.to_px(pts)
            for i, q in enumerate(px):
                if not np.all(np.isfinite(q)):
                    continue
                qi = (int(round(q[0])), int(round(q[1])))
                cv2.circle(img, qi, st.point_radius_px, colours[i], -1, cv2.LINE_AA)
                cv2.circle(img, qi, st.point_radius_px, (0, 0, 0), 1, cv2.LINE_AA)
                if labels is not None and i < len(labels) and labels[i]:
                    cv2.putText(
                        img, str(labels[i]), (qi[0] + 6, qi[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (255, 255, 255), 1, cv2.LINE_AA,
                    )  # fmt: skip
        if caption:
            img = draw_caption(img, caption)
        return img


def _group_colours(groups: Sequence[object] | None, n: int) -> list[Color]:
    if groups is None:
        return [PALETTE[0]] * n
    order: dict[object, int] = {}
    out = []
    for g in list(groups)[:n]:
        k = order.setdefault(g, len(order))
        out.append(PALETTE[k % len(PALETTE)])
    return out + [PALETTE[0]] * (n - len(out))


def view_footprint(
    camera: Camera,
    image_wh: tuple[int, int],
    samples_per_side: int = 24,
    max_range_m: float = 120.0,
    clip_m: tuple[float, float, float, float] | None = None,
) -> FloatArray | None:
    """The ground area a camera sees: its image border back-projected onto z = 0, cut at the horizon.

    Border pixels whose rays miss the ground (above the horizon) or reach it further than ``max_range_m`` from
    the camera are replaced by the point at ``max_range_m`` along the ray's ground direction, so the polygon
    stays finite and follows the view's sides. With ``clip_m`` the polygon is then cut to that rectangle; a
    large ``max_range_m`` with a clip draws the view to the horizon or the rectangle's edge, whichever is nearer,
    and the outline no longer jumps when a border pixel's ray crosses the range.

    Args:
        camera: the camera. image_wh: (W, H) of its image. clip_m: (x_min, y_min, x_max, y_max) metres.

    Returns:
        (M, 2) pitch metres (a polygon, in border order), or None when no border ray points towards the ground.
    """
    w, h = image_wh
    t = np.linspace(0.0, 1.0, samples_per_side, endpoint=False)
    border = np.concatenate(
        [
            np.column_stack([t * (w - 1), np.zeros_like(t)]),
            np.column_stack([np.full_like(t, w - 1), t * (h - 1)]),
            np.column_stack([(1 - t) * (w - 1), np.full_like(t, h - 1)]),
            np.column_stack([np.zeros_like(t), (1 - t) * (h - 1)]),
        ]
    )
    rays = camera.pixel_rays(border)
    c = camera.position
    ground = camera.image_to_pitch(border)
    dist = np.linalg.norm(ground[:, :2] - c[:2], axis=1)
    far = ~np.isfinite(dist) | (dist > max_range_m)
    if far.all() and not (rays[:, 2] > 0).any():
        return None
    dirs = rays[:, :2]
    norm = np.linalg.norm(dirs, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        dirs = dirs / norm
    far_pts = c[:2] + max_range_m * dirs
    out = np.where(far[:, None], far_pts, ground[:, :2])
    out = out[np.all(np.isfinite(out), axis=1)]
    if clip_m is not None and len(out) >= 3:
        out = _clip_polygon(out, clip_m)
    return out if len(out) >= 3 else None


def _clip_polygon(poly: FloatArray, box: tuple[float, float, float, float]) -> FloatArray:
    """Sutherland-Hodgman: ``poly`` (M, 2) cut to the rectangle ``box`` (x_min, y_min, x_max, y_max)."""
    pts = [tuple(p) for p in poly]
    for axis, bound, keep_below in ((0, box[0], False), (1, box[1], False), (0, box[2], True), (1, box[3], True)):
        if not pts:
            break

        def inside(p: tuple[float, ...], axis: int = axis, bound: float = bound, below: bool = keep_below) -> bool:
            return p[axis] <= bound if below else p[axis] >= bound

        res: list[tuple[float, ...]] = []
        for i, cur in enumerate(pts):
            prev = pts[i - 1]
            if inside(cur) != inside(prev):
                u = (bound - prev[axis]) / (cur[axis] - prev[axis])
                res.append(tuple(prev[k] + u * (cur[k] - prev[k]) for k in range(2)))
            if inside(cur):
                res.append(cur)
        pts = res
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def side_by_side(left: np.ndarray, right: np.ndarray, height: int | None = None) -> np.ndarray:
    """Two images next to each other at a common height (the second one is resized)."""
    h = height or left.shape[0]

    def fit(im: np.ndarray) -> np.ndarray:
        s = h / im.shape[0]
        return cv2.resize(im, (max(1, int(round(im.shape[1] * s))), h), interpolation=cv2.INTER_AREA)

    return np.hstack([fit(_as_bgr(left)), fit(_as_bgr(right))])


def minimap_for(
    camera: Camera | None,
    points_m: npt.ArrayLike | None = None,
    groups: Sequence[object] | None = None,
    style: MinimapStyle = MinimapStyle(),
    **kwargs: object,
) -> np.ndarray:
    """One-call minimap (see :meth:`Minimap.draw`)."""
    return Minimap(style=style).draw(camera, points_m, groups, **kwargs)  # type: ignore[arg-type]
