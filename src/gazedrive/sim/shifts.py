"""Visual shifts at test time: the same tracks and physics, drawn differently.

A driver cloned from frames may rely on what the frames happen to look like rather than on
the road. :class:`Shift` redraws the world a drive sees without touching the simulation: the
Box2D bodies, the car, the rewards and the track are CarRacing's own, so a driver that reads
the state (the oracle) drives exactly as without the shift (tested), and any change in a
pixel driver's score is the shift's doing. The named shifts (:data:`SHIFTS`):

``colors``          road, grass and field recoloured per track as CarRacing's
                    ``domain_randomize`` does (road and field uniform in [0, 210]³, grass the
                    field plus 20 on one channel), and the hood camera's sky recoloured
``fake-lane``       a second, road-coloured lane of the road's width beside the real one, a
                    grass gap beyond the kerb, on one side chosen per track (the perturbation
                    that fooled CarRacing's AttentionAgent, Tang, Nguyen & Ha 2020); cut
                    where a bend would bring it onto the road
``patches``         bright quads standing on the grass beside the road
``moving-patches``  the same, sliding back and forth along the road
``blur``            a Gaussian blur of the camera's image (σ = 1.2 px at 96 px, scaled)
``noise``           Gaussian sensor noise (σ = 12 of 255 per channel), new every frame

World shifts act on what both renderers draw: the env's colours (``road_color``,
``bg_color``, ``grass_color``, the tiles' colour arrays, which only the renderers and the
contact listener's repaint read) and extra ground quads appended to ``road_poly``, the
render-only list of (vertices, colour) that CarRacing's own top-down view and the hood
renderer both draw; no quad is a Box2D body. Pixel shifts act on the rendered frame, above
the top view's HUD (an instrument, not the camera). Every shift draws its randomness from
its own generator seeded by the track seed (and the step, for noise and motion) only, so the
same track gives the same frames, and shifts composed together each look as they do alone.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.envs.box2d.car_racing import BORDER, TRACK_WIDTH

from gazedrive.errors import GazedriveError

WORLD_SHIFTS = ("colors", "fake-lane", "patches", "moving-patches")
PIXEL_SHIFTS = ("blur", "noise")  # optics, then the sensor
SHIFTS = (*WORLD_SHIFTS, *PIXEL_SHIFTS)  # the order they are applied in
ALL = "all"
# Each shift's generator: np.random.default_rng([track seed, salt(, step)]).
_SALT = {name: 7_000 + i for i, name in enumerate(SHIFTS)}

FAKE_LANE_GAP = 2.5  # world units of grass between the kerb's outer edge and the fake lane
KERB_OUTER = TRACK_WIDTH + BORDER  # farthest road or kerb pixel from the centre line
CLEARANCE = KERB_OUTER + 1.0  # what a shift's quad keeps from the centre line, at least
NOISE_SIGMA = 12.0  # of 255
BLUR_SIGMA_96 = 1.2  # pixels at a 96-px frame; scaled with the frame's width
PATCHES_PER_TILE = 1 / 5
MOTION_PERIOD_STEPS = (75, 200)  # a moving patch's back-and-forth, steps (50 per second)


def shift_names(names: Iterable[str], source: str = "--shift") -> tuple[str, ...]:
    """The shifts ``names`` ask for, in :data:`SHIFTS` order, once each (``all``: every
    one); a one-line GazedriveError naming ``source`` for an unknown name."""
    wanted = set()
    for name in (names,) if isinstance(names, str) else names:
        if name == ALL:
            wanted.update(SHIFTS)
        elif name in SHIFTS:
            wanted.add(name)
        else:
            raise GazedriveError(
                f"{source}: unknown shift {name!r}; expected one of {', '.join(SHIFTS)} or {ALL}"
            )
    return tuple(n for n in SHIFTS if n in wanted)


def shift_variants(items: Iterable[str], source: str = "--shift") -> list[tuple[str, ...]]:
    """The variants an evaluation compares with clean driving: each item is one variant,
    ``a+b`` composes shifts into one, and ``all`` stands for every shift on its own."""
    variants: list[tuple[str, ...]] = []
    for item in items:
        group = [(n,) for n in SHIFTS] if item == ALL else [shift_names(item.split("+"), source)]
        variants += [v for v in group if v and v not in variants]
    return variants


def variant_name(names: Sequence[str]) -> str:
    return "+".join(names)


# ----- the world: colours and ground quads ------------------------------------------------
def _centre_distance(points: np.ndarray, track_xy: np.ndarray) -> np.ndarray:
    """Distance of each point (M, 2) to the closed centre line (N, 2)."""
    a = track_xy
    ab = np.roll(a, -1, axis=0) - a
    ab_ab = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    out = np.empty(len(points))
    for start in range(0, len(points), 1024):  # (1024, N, 2) at a time: a few MB
        ap = points[start : start + 1024, None, :] - a[None]
        t = np.clip(np.einsum("mij,ij->mi", ap, ab) / ab_ab, 0.0, 1.0)
        d = ap - t[..., None] * ab[None]
        out[start : start + 1024] = np.sqrt(np.einsum("mij,mij->mi", d, d).min(1))
    return out


def _point_edge_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to each segment a→b (E, 2): shape (E, N)."""
    ab = b - a
    ap = points[None, :, :] - a[:, None, :]
    t = np.clip(
        np.einsum("enj,ej->en", ap, ab) / np.maximum((ab * ab).sum(1), 1e-12)[:, None], 0, 1
    )
    d = ap - t[..., None] * ab[:, None, :]
    return np.sqrt(np.einsum("enj,enj->en", d, d))


def _clear_of_road(quads: np.ndarray, track_xy: np.ndarray) -> np.ndarray:
    """Which convex quads (K, 4, 2) keep CLEARANCE from the centre line everywhere, so lie
    off the road and its kerbs with a unit to spare.

    Two disjoint convex shapes are nearest at a vertex of one and an edge of the other, so
    the quad–polyline distance is the least of its vertices' distances to the centre line's
    segments and the centre points' distances to its edges; a centre point inside the quad
    is distance 0. (A centre segment, 3.5 units, is shorter than CLEARANCE, so one crossing
    the quad has an end within CLEARANCE of an edge.)"""
    if not len(quads):
        return np.zeros(0, bool)
    vertex = _centre_distance(quads.reshape(-1, 2), track_xy).reshape(len(quads), 4).min(1)
    a, b = quads, np.roll(quads, -1, axis=1)
    edge = _point_edge_distance(track_xy, a.reshape(-1, 2), b.reshape(-1, 2))
    edge = edge.reshape(len(quads), 4, -1).min((1, 2))
    ab, ap = b - a, track_xy[None, None] - a[:, :, None]  # (K, 4, 2), (K, 4, N, 2)
    cross = ab[:, :, None, 0] * ap[..., 1] - ab[:, :, None, 1] * ap[..., 0]
    inside = ((cross >= 0).all(1) | (cross <= 0).all(1)).any(1)
    return (np.minimum(vertex, edge) > CLEARANCE) & ~inside


def _recolour(env: Any, rng: np.random.Generator) -> None:
    """CarRacing's ``domain_randomize`` colours, drawn from ``rng``: every tile keeps its
    offset from the road colour (CarRacing's 3-tone shading, zero for a tile the car has
    already repainted), and the contact listener repaints with the new ``road_color``."""
    road = rng.uniform(0, 210, size=3)
    bg = rng.uniform(0, 210, size=3)
    grass = bg.copy()
    grass[rng.integers(3)] += 20
    old_road = np.asarray(env.road_color, np.float64)
    for tile in env.road:
        tile.color[:] = road + (np.asarray(tile.color, np.float64) - old_road)
    env.road_color, env.bg_color, env.grass_color = road, bg, grass
    horizon = rng.uniform(60, 255, size=3)
    env.sky_colors = (horizon * rng.uniform(0.35, 0.8), horizon)  # (top, horizon): hood only


def _fake_lane(env: Any, rng: np.random.Generator) -> list[tuple[list, tuple]]:
    """Quads of a road-wide lane parallel to the road, FAKE_LANE_GAP beyond the kerb on a
    side drawn per track, shaded as CarRacing shades its tiles; the quads a bend would bring
    onto the road are left out."""
    track = np.asarray(env.track, np.float64)
    beta, xy = track[:, 1], track[:, 2:4]
    normal = np.stack([np.cos(beta), np.sin(beta)], -1)  # CarRacing's "+ TRACK_WIDTH" side
    side = float(rng.choice([-1.0, 1.0]))
    inner = xy + side * (KERB_OUTER + FAKE_LANE_GAP) * normal[:, :]
    outer = xy + side * (KERB_OUTER + FAKE_LANE_GAP + 2 * TRACK_WIDTH) * normal
    prev = np.roll(np.arange(len(track)), 1)  # tile i spans track[i - 1] .. track[i]
    quads = np.stack([inner, outer, outer[prev], inner[prev]], 1)
    keep = _clear_of_road(quads, xy)
    road = np.asarray(env.road_color, np.float64)
    return [
        (quads[i].tolist(), tuple((road + 0.01 * (i % 3) * 255).tolist()))
        for i in np.flatnonzero(keep).tolist()
    ]


def _bright(rng: np.random.Generator) -> tuple[float, float, float]:
    """A saturated colour, unlike any road, grass or kerb: one channel high, one low."""
    rgb = rng.uniform(0, 255, 3)
    high, low = rng.permutation(3)[:2]
    rgb[high], rgb[low] = rng.uniform(220, 255), rng.uniform(0, 50)
    return tuple(rgb.tolist())


class _Patches:
    """Quads on the grass near the road, still or sliding along it: each anchored beside a
    random tile, 5–12 units wide, 0.5–8 units beyond the kerb's clearance."""

    def __init__(self, env: Any, rng: np.random.Generator, moving: bool) -> None:
        track = np.asarray(env.track, np.float64)
        xy, beta = track[:, 2:4], track[:, 1]
        n = max(1, round(len(track) * PATCHES_PER_TILE))
        tile = rng.integers(len(track), size=n)
        side = rng.choice([-1.0, 1.0], size=n)
        size = rng.uniform(5.0, 12.0, size=n)
        gap = rng.uniform(0.5, 8.0, size=n)
        spin = rng.uniform(0.0, math.pi / 2, size=n)
        normal = np.stack([np.cos(beta[tile]), np.sin(beta[tile])], -1)
        along = np.stack([-normal[:, 1], normal[:, 0]], -1)
        reach = CLEARANCE + gap + size * math.sqrt(0.5)  # the corners stay off the kerb
        centre = xy[tile] + (side * reach)[:, None] * normal
        corner = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64) * 0.5
        c, s = np.cos(spin), np.sin(spin)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
        self.base = centre[:, None, :] + np.einsum("nij,kj->nki", rot, corner) * size[:, None, None]
        self.colours = [_bright(rng) for _ in range(n)]
        self.along = along
        self.amplitude = rng.uniform(3.0, 8.0, size=n) if moving else np.zeros(n)
        self.period = rng.uniform(*MOTION_PERIOD_STEPS, size=n)
        self.phase = rng.uniform(0.0, 2 * math.pi, size=n)
        # A moving patch is kept only if every place along its path is clear of the road.
        reach_path = np.linspace(-1.0, 1.0, 33) if moving else np.zeros(1)  # ≤ 0.5 apart
        clear = np.ones(n, bool)
        for r in reach_path:
            clear &= _clear_of_road(self._at(r * self.amplitude), xy)
        self.keep = np.flatnonzero(clear)

    def _at(self, offset: np.ndarray) -> np.ndarray:
        return self.base + (offset[:, None] * self.along)[:, None, :]

    def quads(self, step: int) -> list[tuple[list, tuple]]:
        offset = self.amplitude * np.sin(2 * math.pi * step / self.period + self.phase)
        quads = self._at(offset)
        return [(quads[i].tolist(), self.colours[i]) for i in self.keep.tolist()]


# ----- pixels ------------------------------------------------------------------------------
def _gaussian_kernel(sigma: float) -> np.ndarray:
    radius = max(1, math.ceil(3 * sigma))
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of a uint8 (H, W, 3) image, edges replicated, rounded."""
    k = _gaussian_kernel(sigma)
    r = len(k) // 2
    out = image.astype(np.float32)
    for axis in (0, 1):
        pad = [(r, r) if a == axis else (0, 0) for a in range(3)]
        padded = np.pad(out, pad, mode="edge")
        n = out.shape[axis]
        acc = np.zeros_like(out)
        for j, w in enumerate(k):
            acc += w * np.take(padded, np.arange(j, j + n), axis=axis)
        out = acc
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


class Shift:
    """The named shifts applied to one camera's drives (see the module's docstring).

    ``prepare(env, seed)`` after each reset (world shifts), ``before_step(env, step)`` before
    each step (moving patches: where they stand at that step), ``frame(frame, seed, step,
    rows)`` on each rendered frame (pixel shifts, on its first ``rows`` rows)."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = shift_names(names, "shift")
        self.world = tuple(n for n in self.names if n in WORLD_SHIFTS)
        self.pixel = tuple(n for n in self.names if n in PIXEL_SHIFTS)
        self._moving: _Patches | None = None
        self._moving_at: int | None = None  # where the moving quads start in road_poly

    def __bool__(self) -> bool:
        return bool(self.names)

    @staticmethod
    def rng(seed: int, name: str, *more: int) -> np.random.Generator:
        return np.random.default_rng([int(seed), _SALT[name], *more])

    def prepare(self, env: Any, seed: int) -> None:
        """Apply the world shifts to a freshly reset CarRacing env (unwrapped) on track
        ``seed``: colours first, so that the fake lane takes the shifted road's colour."""
        env = getattr(env, "unwrapped", env)
        self._moving = self._moving_at = None
        if "colors" in self.world:
            _recolour(env, self.rng(seed, "colors"))
        extra: list[tuple[list, tuple]] = []
        if "fake-lane" in self.world:
            extra += _fake_lane(env, self.rng(seed, "fake-lane"))
        if "patches" in self.world:
            extra += _Patches(env, self.rng(seed, "patches"), moving=False).quads(0)
        if extra:
            env.road_poly.extend(extra)
        if "moving-patches" in self.world:
            self._moving = _Patches(env, self.rng(seed, "moving-patches"), moving=True)
            self._moving_at = len(env.road_poly)
            env.road_poly.extend(self._moving.quads(0))

    def before_step(self, env: Any, step: int) -> None:
        """Move the moving patches to where they stand at ``step`` (steps since reset). The
        env gets a new ``road_poly`` list: the hood renderer reloads a world whose list is
        another object, not one whose quads moved in place."""
        if self._moving is None:
            return
        env = getattr(env, "unwrapped", env)
        env.road_poly = env.road_poly[: self._moving_at] + self._moving.quads(step)

    def frame(self, frame: np.ndarray, seed: int, step: int, rows: int | None = None) -> np.ndarray:
        """The pixel shifts of one rendered frame (a new array), on its first ``rows`` rows
        (default: all; the top view's HUD rows are left as drawn)."""
        if not self.pixel:
            return frame
        out = np.array(frame, np.uint8, copy=True)
        scene = out[: out.shape[0] if rows is None else rows]
        if "blur" in self.pixel:
            scene[:] = blur(scene, BLUR_SIGMA_96 * out.shape[1] / 96)
        if "noise" in self.pixel:
            noise = self.rng(seed, "noise", int(step)).normal(0.0, NOISE_SIGMA, scene.shape)
            scene[:] = np.clip(np.rint(scene + noise), 0, 255).astype(np.uint8)
        return out
