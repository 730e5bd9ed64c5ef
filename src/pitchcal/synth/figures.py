"""Players, referees and the ball of a synthetic frame, their cast shadows, and the far-to-near drawing order.

A person is an upright, perspective-correct figure of polygons in its own plane (facing the camera,
standing on its ground point), built once per pose and kit (cached); its world vertices are projected
per frame. Shadows of the figures, the goal frames and the ball are cast on the ground along each light,
one mask per light. Goals, people and the ball are then painted far to near (the painter's order), and people
and the ball also mark the occlusion mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import Pitch
from pitchcal.synth.goals import POST_RADIUS_M, draw_goal, goal_parts
from pitchcal.synth.raster import FIXED_SHIFT, FloatArray, fill_polys, pad_polys, project_polys, split_project
from pitchcal.synth.scene import Person, Scene


def _light_shadow(points: FloatArray, light: tuple[float, float, float]) -> FloatArray:
    """(N, 3) world points -> (N, 3) their shadows on the ground along the light's direction of travel."""
    lz = max(light[2], 0.15)
    hgt = -points[:, 2:3]
    out = points + hgt / lz * np.asarray(light)[None, :]
    out[:, 2] = 0.0
    return out


@dataclass(frozen=True)
class Figure:
    """A figure's polygons in its own upright plane: (V, 2) (lateral u, height h) metres, split by offsets."""

    uh: np.ndarray
    offsets: tuple[int, ...]
    colours: tuple[tuple[int, int, int], ...]
    body: tuple[bool, ...]  # parts that cast a shadow and hide the pitch


def _scaled(c: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    return (int(c[0] * k), int(c[1] * k), int(c[2] * k))


@lru_cache(maxsize=4096)
def _figure(
    p: Person,
    kit_shirt: tuple[int, int, int],
    kit_shorts: tuple[int, int, int],
    kit_socks: tuple[int, int, int],
) -> Figure:
    hgt = p.height
    parts: list[tuple[list[tuple[float, float]], tuple[int, int, int], bool]] = []
    hip_h, ankle_h = 0.52 * hgt, 0.05 * hgt
    for side, fx in ((-1.0, -p.stride / 2), (1.0, p.stride / 2)):
        hip_u = side * 0.09

        def leg(t: float, wd: float, hip_u: float = hip_u, fx: float = fx) -> list[tuple[float, float]]:
            cu, ch = hip_u + t * (fx - hip_u), hip_h + t * (ankle_h - hip_h)
            return [(cu - wd, ch), (cu + wd, ch)]

        l0, l1 = leg(0.0, 0.08), leg(1.0, 0.045)
        parts.append(([l0[0], l0[1], l1[1], l1[0]], p.skin, True))
        s0, s1 = leg(0.55, 0.06), leg(1.0, 0.048)
        parts.append(([s0[0], s0[1], s1[1], s1[0]], kit_socks, False))
        parts.append(
            (
                [
                    (fx - 0.06, 0.0),
                    (fx + 0.09, 0.0),
                    (fx + 0.07, ankle_h + 0.02),
                    (fx - 0.05, ankle_h + 0.02),
                ],
                (25, 25, 25),
                True,
            )
        )
    parts.append(
        ([(-0.19, 0.57 * hgt), (0.19, 0.57 * hgt), (0.21, 0.42 * hgt), (-0.21, 0.42 * hgt)], kit_shorts, True)
    )
    for side, sw in ((-1.0, p.arm_swing[0]), (1.0, p.arm_swing[1])):
        sh = (side * 0.2, 0.8 * hgt)
        ln = 0.38 * hgt
        hand = (sh[0] + side * 0.05 + ln * math.sin(sw), sh[1] - ln * math.cos(sw))

        def arm(
            t: float, wd: float, sh: tuple[float, float] = sh, hand: tuple[float, float] = hand
        ) -> list[tuple[float, float]]:
            cu, ch = sh[0] + t * (hand[0] - sh[0]), sh[1] + t * (hand[1] - sh[1])
            return [(cu - wd, ch), (cu + wd, ch)]

        a0, a1, a2 = arm(0.0, 0.05), arm(0.4, 0.045), arm(1.0, 0.035)
        parts.append(([a1[0], a1[1], a2[1], a2[0]], p.skin, True))
        parts.append(([a0[0], a0[1], a1[1], a1[0]], kit_shirt, True))
    torso = [
        (-0.16, 0.83 * hgt),
        (0.16, 0.83 * hgt),
        (0.21, 0.8 * hgt),
        (0.17, 0.55 * hgt),
        (-0.17, 0.55 * hgt),
        (-0.21, 0.8 * hgt),
    ]
    parts.append((torso, kit_shirt, True))
    parts.append(
        (
            [(0.0, 0.83 * hgt), (0.16, 0.83 * hgt), (0.21, 0.8 * hgt), (0.17, 0.55 * hgt), (0.0, 0.55 * hgt)],
            _scaled(kit_shirt, 0.72),
            False,
        )
    )
    parts.append(
        (
            [(-0.045, 0.81 * hgt), (0.045, 0.81 * hgt), (0.045, 0.88 * hgt), (-0.045, 0.88 * hgt)],
            p.skin,
            False,
        )
    )
    ang = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    parts.append(([(0.095 * math.cos(a), 0.93 * hgt + 0.115 * math.sin(a)) for a in ang], p.skin, True))
    hair_ang = np.linspace(0.15, math.pi - 0.15, 8)
    parts.append(([(0.1 * math.cos(a), 0.935 * hgt + 0.125 * math.sin(a)) for a in hair_ang], p.hair, False))
    uh = np.array([v for poly, _, _ in parts for v in poly], dtype=np.float64)
    uh[:, 0] += p.lean * uh[:, 1]
    offsets = tuple(int(x) for x in np.cumsum([0] + [len(poly) for poly, _, _ in parts]))
    return Figure(uh, offsets, tuple(c for _, c, _ in parts), tuple(b for _, _, b in parts))


def figures_world(camera: Camera, scene: Scene) -> list[tuple[Person, Figure, np.ndarray]]:
    """People likely in view with their figure and (V, 3) world vertices (facing the camera)."""
    if not scene.people:
        return []
    feet = np.array([[*p.xy, 0.0] for p in scene.people])
    heads = feet + np.array([0.0, 0.0, -2.0])
    uvf, okf = camera.project(feet)
    uvh, okh = camera.project(heads)
    w, h = 2 * camera.cx, 2 * camera.cy
    out = []
    light = np.asarray(scene.lights[0])
    for i, p in enumerate(scene.people):
        if not (okf[i] and okh[i]):
            continue
        lo = np.minimum(uvf[i], uvh[i])
        hi = np.maximum(uvf[i], uvh[i])
        size = hi[1] - lo[1] + 1.0
        if hi[0] + size < 0 or lo[0] - size > w or hi[1] + size < 0 or lo[1] - size > h:
            continue
        kit = scene.kits[p.kit]
        fig = _figure(p, kit.shirt, kit.shorts, kit.socks)
        foot = feet[i]
        v = foot - camera.position
        e = np.array([-v[1], v[0], 0.0])
        e /= max(float(np.linalg.norm(e)), 1e-9)
        if float(e @ light) > 0:  # darken the half away from the light: mirror the lateral axis
            e = -e
        world = foot[None, :] + fig.uh[:, :1] * e[None, :] + np.outer(-fig.uh[:, 1], [0.0, 0.0, 1.0])
        out.append((p, fig, world))
    return out


def _depth_sorted(camera: Camera, scene: Scene, pitch: Pitch) -> list[tuple[float, str, object]]:
    """Goals, people and the ball as (distance, kind, object), far to near (the painter's order)."""
    items: list[tuple[float, str, object]] = []
    for s in (-1.0, 1.0):
        centre = np.array([s * pitch.length / 2, 0.0, -1.2])
        items.append((float(np.linalg.norm(centre - camera.position)), "goal", s))
    for p in scene.people:
        items.append((float(np.linalg.norm(np.array([*p.xy, -0.9]) - camera.position)), "person", p))
    if scene.ball is not None:
        items.append(
            (float(np.linalg.norm(np.array([*scene.ball, -0.11]) - camera.position)), "ball", scene.ball)
        )
    items.sort(key=lambda it: -it[0])
    return items


def _ball_outline(camera: Camera, xy: tuple[float, float], radius: float = 0.11) -> np.ndarray:
    """(12, 3) world outline of the ball (a disc facing the camera)."""
    c = np.array([xy[0], xy[1], -radius])
    v = c - camera.position
    e1 = np.array([-v[1], v[0], 0.0])
    e1 /= max(np.linalg.norm(e1), 1e-9)
    e2 = np.cross(v / np.linalg.norm(v), e1)
    ang = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    return c + radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)


def _draw_shadows(
    masks: list[np.ndarray],
    camera: Camera,
    scene: Scene,
    pitch: Pitch,
    figures: list[tuple[Person, Figure, np.ndarray]],
) -> None:
    """Cast shadows of people, goal frames and the ball on the ground, one (H, W) uint8 mask per light."""
    for light, mask in zip(scene.lights, masks, strict=True):
        polys: list[np.ndarray] = []
        for _, fig, world in figures:
            sh = _light_shadow(world, light)
            polys += [
                sh[a:b]
                for a, b, body in zip(fig.offsets[:-1], fig.offsets[1:], fig.body, strict=True)
                if body
            ]
        for s in (-1.0, 1.0):
            bars, _, _ = goal_parts(pitch, s)
            for a, b in bars:
                sa, sb = _light_shadow(np.stack([a, b]), light)
                d = sb - sa
                nrm = np.array([-d[1], d[0], 0.0])
                nrm = nrm / max(float(np.linalg.norm(nrm)), 1e-9) * POST_RADIUS_M
                polys.append(np.stack([sa + nrm, sb + nrm, sb - nrm, sa - nrm]))
        if scene.ball is not None:
            polys.append(_light_shadow(_ball_outline(camera, scene.ball), light))
        fill_polys(mask, project_polys(camera, pad_polys(polys), 1.0), 255)


def shadow_mask(
    camera: Camera,
    scene: Scene,
    pitch: Pitch,
    figures: list[tuple[Person, Figure, np.ndarray]],
    w: int,
    h: int,
) -> np.ndarray:
    """(H, W) shadow mask of the figures, goal frames and ball: one per light, summed (uint16 for several lights),
    and blurred at night, where floodlights cast several soft shadows, darker where they cross."""
    masks = [np.zeros((h, w), np.uint8) for _ in scene.lights]
    _draw_shadows(masks, camera, scene, pitch, figures)
    shadow: np.ndarray = masks[0]
    if len(masks) > 1:
        shadow = masks[0].astype(np.uint16)
        for m in masks[1:]:
            shadow += m
    if scene.night and len(masks) > 1:
        shadow = cv2.GaussianBlur(shadow, (0, 0), 1.2 * w / 960.0)
    return shadow


def draw_objects(
    img: np.ndarray,
    occ: np.ndarray,
    camera: Camera,
    scene: Scene,
    pitch: Pitch,
    figures: list[tuple[Person, Figure, np.ndarray]],
) -> None:
    """Goals, people and the ball far to near on ``img``; people and the ball also into ``occ`` (1 = hidden)."""
    by_person = {id(p): (fig, world) for p, fig, world in figures}
    for dist, kind, obj in _depth_sorted(camera, scene, pitch):
        if kind == "goal":
            draw_goal(img, camera, scene, pitch, float(obj), dist, camera.fx)  # type: ignore[arg-type]
        elif kind == "person":
            if id(obj) not in by_person:
                continue
            fig, world = by_person[id(obj)]
            polys = split_project(camera, world, fig.offsets)
            for poly, colour, body in zip(polys, fig.colours, fig.body, strict=True):
                if poly is None:
                    continue
                cv2.fillPoly(img, [poly], colour, lineType=cv2.LINE_AA, shift=FIXED_SHIFT)
                if body:
                    cv2.fillPoly(occ, [poly], 1, lineType=cv2.LINE_8, shift=FIXED_SHIFT)
        else:
            proj = project_polys(camera, _ball_outline(camera, obj)[None], 1.0, min_depth=0.5)  # type: ignore[arg-type]
            fill_polys(img, proj, (240, 240, 240))
            fill_polys(occ, proj, 1, aa=False)
