"""What a synthetic frame shows apart from the camera: stadium, grass, people, light and image effects.

A :class:`Scene` is plain data drawn by :func:`sample_scene` from a random stream; :func:`render_camera` renders
any camera with it, so a sequence of cameras can share one scene (e.g. for video).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH

FloatArray = np.ndarray
BGR = tuple[int, int, int]

__all__ = ["BGR", "Kit", "Person", "Scene", "SceneConfig", "sample_scene"]


@dataclass(frozen=True)
class SceneConfig:
    """Probabilities and ranges of the scene content and image effects (all on by default).

    Attributes:
        players: draw players, goalkeepers and referees.
        max_people: upper bound on people on the pitch (22 players + referees).
        half_shadow_prob: probability of a stand's shadow over part of the pitch.
        night_prob: probability of a floodlit night match: dark bluish sky and stands, a brighter pitch under
            2-4 floodlights (one soft shadow per light, crossing), light falling off towards the pitch's edges,
            stronger vignetting, bloom and lens-flare blobs from floodlights in view, stronger sensor noise.
        motion_blur_prob, blur_prob: probabilities of motion blur (camera pan) and of a soft (defocused) image.
        noise_sigma_max: largest sensor-noise standard deviation (8-bit levels).
        jpeg_prob, jpeg_quality: probability of JPEG artefacts and their quality range.
        overlay_prob: probability of a broadcast score overlay (an occluder in a corner).
    """

    players: bool = True
    max_people: int = 25
    half_shadow_prob: float = 0.3
    night_prob: float = 0.3
    motion_blur_prob: float = 0.2
    blur_prob: float = 0.35
    noise_sigma_max: float = 4.0
    jpeg_prob: float = 0.7
    jpeg_quality: tuple[int, int] = (35, 95)
    overlay_prob: float = 0.4


@dataclass(frozen=True)
class Kit:
    """Colours of one team's (or the referees') kit, BGR."""

    shirt: BGR
    shorts: BGR
    socks: BGR


@dataclass(frozen=True)
class Person:
    """A player or referee standing on the pitch.

    Attributes:
        xy: (2,) foot position on the ground, metres. height: metres. kit: index into ``Scene.kits``.
        stride: lateral distance between the feet (metres). arm_swing: arm angles (rad, left, right).
        skin, hair: BGR. lean: sideways lean (rad).
    """

    xy: tuple[float, float]
    height: float
    kit: int
    stride: float
    arm_swing: tuple[float, float]
    skin: BGR
    hair: BGR
    lean: float = 0.0


@dataclass(frozen=True)
class Scene:
    """Everything a frame shows besides the camera; see :func:`sample_scene` for the ranges."""

    # grass and markings
    grass_bgr: tuple[float, float, float]
    stripe_width_m: float
    stripe_axis: int  # 0: bands of constant x, 1: of constant y, 2: checkerboard, 3: rings, 4: diagonal
    stripe_contrast: float
    grass_texture: float
    grass_patchiness: float
    texture_offset: tuple[float, float]
    line_bgr: tuple[float, float, float]
    line_wear: float
    line_half_width_m: float
    # stadium
    board_gap_ends_m: float
    board_gap_sides_m: float
    board_height_m: float
    board_tile: int
    board_offset_m: float
    stand_gap_m: float
    stand_front_m: float
    stand_angle_deg: float
    stand_top_m: float
    facade_m: float
    crowd_offset: tuple[float, float]
    crowd_tint: tuple[float, float, float]
    surround_bgr: tuple[float, float, float]
    wall_bgr: tuple[float, float, float]
    facade_bgr: tuple[float, float, float]
    sky_horizon_bgr: tuple[float, float, float]
    sky_zenith_bgr: tuple[float, float, float]
    # goals
    net_depth_top_m: float
    net_depth_bottom_m: float
    net_bgr: tuple[int, int, int]
    net_alpha: float
    # people
    kits: tuple[Kit, ...]
    people: tuple[Person, ...]
    ball: tuple[float, float] | None
    # light
    lights: tuple[
        tuple[float, float, float], ...
    ]  # unit directions of travel of the light (z > 0: downwards)
    shadow_strength: float
    half_shadow: tuple[float, float, float] | None  # line a x + b y + c = 0 in metres; shadow where > 0
    half_shadow_strength: float
    gain_bgr: tuple[float, float, float]
    gamma: float
    contrast: float
    vignette: int
    # image effects
    blur_sigma: float
    motion_blur: tuple[int, float] | None  # (length px at 960 wide, angle deg)
    noise_sigma: float
    jpeg_quality: int | None
    overlay: tuple[int, int] | None = field(default=None)  # (corner 0..3, style seed)
    # night: floodlights (world positions, metres) that bloom and flare when in view, the pitch's light falloff
    night: bool = False
    floodlights: tuple[tuple[float, float, float], ...] = ()
    flare_strength: float = 0.0
    light_falloff: float = 0.0  # relative darkening of the grass from the centre spot to the corners


_SHIRTS: tuple[BGR, ...] = (
    (30, 30, 200), (200, 90, 20), (245, 245, 245), (25, 25, 25), (20, 200, 250), (60, 20, 120),
    (200, 200, 80), (20, 110, 240), (140, 40, 20), (90, 160, 40), (200, 60, 170), (120, 120, 120),
    (40, 40, 110), (250, 220, 180), (0, 140, 255), (60, 60, 60),
)  # fmt: skip
_SKINS: tuple[BGR, ...] = ((150, 180, 225), (120, 155, 205), (85, 115, 165), (55, 75, 115), (40, 55, 85))
_HAIRS: tuple[BGR, ...] = ((20, 20, 25), (30, 45, 70), (60, 90, 140), (15, 15, 15), (110, 150, 190))


def _colour_distance(a: BGR, b: BGR) -> float:
    return float(np.linalg.norm(np.subtract(a, b, dtype=float)))


def _kits(rng: np.random.Generator, grass: tuple[float, float, float]) -> tuple[Kit, ...]:
    """Team A, team B, goalkeeper A, goalkeeper B, referees: shirts far from each other and from the grass."""
    chosen: list[BGR] = []
    order = rng.permutation(len(_SHIRTS))
    for i in order:
        c = _SHIRTS[int(i)]
        if _colour_distance(c, tuple(int(v) for v in grass)) < 90:  # type: ignore[arg-type]
            continue
        if all(_colour_distance(c, d) > 110 for d in chosen):
            chosen.append(c)
        if len(chosen) == 5:
            break
    while len(chosen) < 5:
        chosen.append(_SHIRTS[int(rng.integers(len(_SHIRTS)))])
    kits = []
    for c in chosen:
        shorts = c if rng.random() < 0.35 else ((245, 245, 245) if rng.random() < 0.5 else (25, 25, 30))
        socks = c if rng.random() < 0.6 else shorts
        kits.append(Kit(c, shorts, socks))
    return tuple(kits)


def _view_centre(camera: Camera) -> FloatArray:
    """(2,) where the optical axis meets the ground (clipped to the pitch), the likely centre of play."""
    p = camera.image_to_pitch(np.array([[camera.cx, camera.cy * 1.1]]))[0]
    hl, hw = SOCCERNET_PITCH.length / 2, SOCCERNET_PITCH.width / 2
    if not np.all(np.isfinite(p)):
        return np.zeros(2)
    return np.array([np.clip(p[0], -hl, hl), np.clip(p[1], -hw, hw)])


def _people(rng: np.random.Generator, camera: Camera, cfg: SceneConfig) -> tuple[Person, ...]:
    if not cfg.players or cfg.max_people <= 0:
        return ()
    hl, hw = SOCCERNET_PITCH.length / 2, SOCCERNET_PITCH.width / 2
    centre = _view_centre(camera)
    spread = np.array([rng.uniform(8.0, 22.0), rng.uniform(6.0, 16.0)])
    spots: list[tuple[float, float, int]] = []
    for team in (0, 1):
        for _ in range(10):
            xy = centre + rng.normal(0.0, 1.0, 2) * spread
            spots.append(
                (float(np.clip(xy[0], -hl + 1, hl - 1)), float(np.clip(xy[1], -hw + 0.5, hw - 0.5)), team)
            )
    for gk, side in ((2, -1.0), (3, 1.0)):
        spots.append((side * (hl - rng.uniform(1.0, 14.0)), float(rng.normal(0.0, 5.0)), gk))
    spots.append((float(centre[0] + rng.normal(0, 8)), float(centre[1] + rng.normal(0, 6)), 4))
    # assistant referees on the touch lines
    spots.append((float(rng.uniform(-hl, 0.0)), -hw - 0.8, 4))
    spots.append((float(rng.uniform(0.0, hl)), hw + 0.8, 4))
    rng.shuffle(spots)  # type: ignore[arg-type]
    people = []
    for x, y, kit in spots[: cfg.max_people]:
        running = rng.random() < 0.6
        stride = float(rng.uniform(0.25, 0.75) if running else rng.uniform(0.05, 0.3))
        swing = float(rng.uniform(0.2, 0.7) if running else rng.uniform(0.05, 0.25))
        people.append(
            Person(
                xy=(x, y),
                height=float(rng.uniform(1.68, 1.95)),
                kit=kit,
                stride=stride,
                arm_swing=(swing * float(rng.choice([-1, 1])), swing * float(rng.choice([-1, 1]))),
                skin=_SKINS[int(rng.integers(len(_SKINS)))],
                hair=_HAIRS[int(rng.integers(len(_HAIRS)))],
                lean=float(rng.normal(0.0, 0.06)),
            )
        )
    return tuple(people)


def _unit(vec: FloatArray | list[float]) -> tuple[float, float, float]:
    v = np.asarray(vec, dtype=np.float64)
    v = v / np.linalg.norm(v)
    return (float(v[0]), float(v[1]), float(v[2]))


def _grass_and_lines(rng: np.random.Generator, night: bool) -> tuple[tuple[float, ...], int, np.ndarray]:
    """The grass colour (BGR), the mowing pattern's axis and the line colour, drawn in :func:`sample_scene`'s
    order (a scene of one seed never changes)."""
    # grass: green with a hue/brightness spread; a third of pitches from a wider range between yellowish
    # (dry, sunlit) and dark blue-green (wet, shaded); brighter and more saturated under floodlights
    g = rng.uniform(0.75, 1.15) * (rng.uniform(1.0, 1.2) if night else 1.0)
    grass = (rng.uniform(25, 70) * g, rng.uniform(110, 150) * g, rng.uniform(35, 85) * g)
    if rng.random() < 0.35:
        yellow = np.array([rng.uniform(35, 60), rng.uniform(140, 170), rng.uniform(105, 140)])
        blue = np.array([rng.uniform(70, 100), rng.uniform(90, 120), rng.uniform(15, 35)])
        mix = rng.uniform(0.0, 1.0)
        grass = tuple(float(v) for v in ((1 - mix) * yellow + mix * blue) * g)  # type: ignore[assignment]
    stripe_axis = int(rng.choice([0, 0, 0, 0, 0, 1, 1, 2, 3, 4]))
    lines = 1.15 * np.array([236.0, 240.0, 238.0]) * rng.uniform(0.85, 1.0)
    lines = 0.9 * lines + 0.1 * np.array(grass)
    return grass, stripe_axis, lines


def _sky(rng: np.random.Generator, night: bool) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The sky's horizon and zenith colours (both day and night colours are drawn, so the draws that follow do
    not depend on ``night``)."""
    sky_day = (rng.uniform(200, 245), rng.uniform(170, 210), rng.uniform(120, 170))
    sky_night = (rng.uniform(20, 50), rng.uniform(10, 30), rng.uniform(5, 20))
    horizon = sky_night if night else sky_day
    return horizon, tuple(c * 0.75 for c in horizon)


def _lights(
    rng: np.random.Generator, night: bool
) -> tuple[tuple[tuple[float, float, float], ...], float, tuple[tuple[float, float, float], ...]]:
    """Light directions (the sun, or 2-4 floodlight directions at night), the players' shadow strength and, at
    night, the floodlights' positions: pylons at the corners and lamps along the roofs, high above the stands."""
    if night:
        lights = tuple(
            _unit([math.cos(a), math.sin(a), rng.uniform(1.0, 2.5)])
            for a in rng.uniform(0, 2 * math.pi, int(rng.integers(2, 5)))
        )
        shadow_strength = float(rng.uniform(0.12, 0.25))
    else:
        a = rng.uniform(0, 2 * math.pi)
        lights = (_unit([math.cos(a), math.sin(a), rng.uniform(0.5, 2.0)]),)
        shadow_strength = float(rng.uniform(0.3, 0.5))
    floodlights: tuple[tuple[float, float, float], ...] = ()
    if night:
        hl, hw = SOCCERNET_PITCH.length / 2, SOCCERNET_PITCH.width / 2
        spots = [
            (sx * (hl + rng.uniform(5, 20)), sy * (hw + rng.uniform(5, 20)))
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
        spots += [(float(rng.uniform(-hl, hl)), float(rng.choice([-1, 1])) * (hw + rng.uniform(15, 35)))
                  for _ in range(int(rng.integers(0, 4)))]  # fmt: skip
        floodlights = tuple((float(x), float(y), -float(rng.uniform(25, 55))) for x, y in spots)
    return lights, shadow_strength, floodlights


def _roof_shadow_line(rng: np.random.Generator) -> tuple[float, float, float]:
    """The shadow of a stand's roof: a line roughly along the pitch (a x + b y + c, > 0 on the shadowed side)."""
    ang = math.radians(rng.normal(0.0, 12.0))
    y0 = rng.uniform(-30.0, 25.0)
    line = (-math.sin(ang), math.cos(ang), -y0)  # > 0 on the side of larger y
    if rng.random() < 0.5:
        return (-line[0], -line[1], -line[2])
    return line


def sample_scene(rng: np.random.Generator, camera: Camera, cfg: SceneConfig | None = None) -> Scene:
    """Draw a scene (stadium, grass, people near the camera's view, light, effects) from ``rng``."""
    cfg = cfg or SceneConfig()
    night = rng.random() < cfg.night_prob
    grass, stripe_axis, lines = _grass_and_lines(rng, night)
    horizon, zenith = _sky(rng, night)
    lights, shadow_strength, floodlights = _lights(rng, night)
    half_shadow = _roof_shadow_line(rng) if not night and rng.random() < cfg.half_shadow_prob else None
    gain = rng.uniform(0.9, 1.1, 3) * rng.uniform(0.8, 1.15)
    motion = None
    if rng.random() < cfg.motion_blur_prob:
        motion = (int(rng.integers(3, 10)), float(rng.normal(0.0, 8.0)))
    grass_t = tuple(float(v) for v in grass)
    # at night the stands and walls sit in the dark, bluish (BGR factors)
    night_bg = np.array([0.6, 0.45, 0.4]) * rng.uniform(0.7, 1.0) if night else np.ones(3)
    noise_sigma = float(rng.uniform(0.0, cfg.noise_sigma_max))
    if night:
        noise_sigma = noise_sigma * 1.5 + 0.3 * cfg.noise_sigma_max
    return Scene(
        grass_bgr=grass_t,  # type: ignore[arg-type]
        stripe_width_m=float(math.exp(rng.uniform(math.log(2.5), math.log(11.0)))),
        stripe_axis=stripe_axis,
        stripe_contrast=float(rng.uniform(0.03, 0.12)),
        grass_texture=float(rng.uniform(0.03, 0.08)),
        grass_patchiness=float(rng.uniform(0.02, 0.07)),
        texture_offset=(float(rng.uniform(0, 100)), float(rng.uniform(0, 100))),
        line_bgr=tuple(float(v) for v in np.minimum(lines, 255.0)),  # type: ignore[arg-type]
        line_wear=float(rng.uniform(0.1, 0.6)),
        line_half_width_m=0.06,
        board_gap_ends_m=float(rng.uniform(3.0, 7.0)),
        board_gap_sides_m=float(rng.uniform(3.0, 6.0)),
        board_height_m=float(rng.uniform(0.8, 1.0)),
        board_tile=int(rng.integers(4)),
        board_offset_m=float(rng.uniform(0, 200)),
        stand_gap_m=float(rng.uniform(1.5, 6.0)),
        stand_front_m=float(rng.uniform(1.0, 2.5)),
        stand_angle_deg=float(rng.uniform(25.0, 45.0)),
        stand_top_m=float(rng.uniform(10.0, 45.0)),
        facade_m=float(rng.uniform(3.0, 10.0)),
        crowd_offset=(float(rng.uniform(0, 200)), float(rng.uniform(0, 50))),
        crowd_tint=tuple(float(v) for v in rng.uniform(0.45, 0.8, 3) * (night_bg if night else 1.0)),  # type: ignore[arg-type]
        surround_bgr=(float(rng.uniform(30, 90)), float(rng.uniform(60, 110)), float(rng.uniform(30, 90))),
        wall_bgr=tuple(float(v) for v in rng.uniform(30, 90, 3) * night_bg),  # type: ignore[arg-type]
        facade_bgr=tuple(float(v) for v in rng.uniform(20, 80, 3) * night_bg),  # type: ignore[arg-type]
        sky_horizon_bgr=tuple(float(v) for v in horizon),  # type: ignore[arg-type]
        sky_zenith_bgr=tuple(float(v) for v in zenith),  # type: ignore[arg-type]
        net_depth_top_m=float(rng.uniform(0.8, 1.6)),
        net_depth_bottom_m=float(rng.uniform(1.8, 2.6)),
        net_bgr=(235, 235, 235) if rng.random() < 0.8 else (40, 40, 40),
        net_alpha=float(rng.uniform(0.25, 0.5)),
        kits=_kits(rng, grass_t),  # type: ignore[arg-type]
        people=_people(rng, camera, cfg),
        ball=tuple(float(v) for v in _view_centre(camera) + rng.normal(0, 5, 2))
        if rng.random() < 0.7
        else None,  # type: ignore[arg-type]
        lights=lights,
        shadow_strength=shadow_strength,
        half_shadow=half_shadow,  # type: ignore[arg-type]
        half_shadow_strength=float(rng.uniform(0.25, 0.5)),
        gain_bgr=tuple(float(v) for v in gain),  # type: ignore[arg-type]
        gamma=float(rng.uniform(0.85, 1.15)),
        contrast=float(rng.uniform(0.9, 1.15)),
        vignette=int(rng.integers(2, 5)) if night else int(rng.integers(0, 5)),
        blur_sigma=float(rng.uniform(0.4, 1.1)) if rng.random() < cfg.blur_prob else 0.0,
        motion_blur=motion,
        noise_sigma=noise_sigma,
        jpeg_quality=int(rng.integers(cfg.jpeg_quality[0], cfg.jpeg_quality[1] + 1))
        if rng.random() < cfg.jpeg_prob
        else None,
        overlay=(int(rng.integers(2)), int(rng.integers(1000))) if rng.random() < cfg.overlay_prob else None,
        night=night,
        floodlights=floodlights,
        flare_strength=float(rng.uniform(0.3, 1.0)) if night else 0.0,
        light_falloff=float(rng.uniform(0.05, 0.2)) if night else 0.0,
    )
