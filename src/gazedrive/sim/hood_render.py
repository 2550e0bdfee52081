"""Draw hood-camera frames of the CarRacing world on the CPU.

The world is CarRacing's own: ``env.unwrapped.road_poly`` (road tiles and red/white kerbs,
quads on the ground), the grass squares CarRacing's ``_render_road`` draws (a lattice of
``GRASS_DIM`` squares in ``grass_color`` on a ``bg_color`` field), and a sky above the
horizon. Everything lies on one plane, so the projection of the plane is one-to-one and two
polygons overlap in the frame exactly where they overlap on the ground: drawing in CarRacing's
own layer order (field, grass, then ``road_poly`` in list order) gives the same layering as
the top-down view, which sorting by depth would not where kerbs and tiles overlap in bends.

Per frame, all polygon vertices go to camera coordinates in one numpy pass; polygons wholly
behind the near plane, beyond the draw distance or outside a side/bottom plane of the view are
culled. Polygons within a guard band around the frame are drawn as they are; the few that
reach behind the near plane or far outside the frame (the ones around the car) are clipped
against the near, side and bottom planes first, which keeps a tile under the car correct and
the rasteriser's work bounded. The polygons are filled with PIL's ImageDraw fill rule on an
image ``supersample`` times the frame size, and the frame is the mean of each s × s block
(antialiasing). PIL's rule rather than pygame.draw's: pygame rounds vertices to whole pixels
and overhangs slanted edges by up to a pixel; PIL's edges land within about a third of a
(sub-)pixel of the exact ones.

Two rasterisers give the same frames, bit for bit: ``raster="numba"`` (the default), the whole
per-frame path compiled in :mod:`gazedrive.sim.hood_raster`, and ``raster="pil"``, numpy
projection and Python clipping around one call into PIL's C core per polygon (about 2 µs
each; the reference the compiled path is tested against, 5–10× slower per frame).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Protocol

import numpy as np
from gymnasium.envs.box2d.car_racing import GRASS_DIM
from PIL import Image, ImageDraw

SKY_TOP = np.array([92.0, 140.0, 212.0])  # zenith-ish blue at the frame's top row
SKY_HORIZON = np.array([200.0, 218.0, 236.0])  # pale haze where the sky meets the ground
GUARD = 0.5  # fraction of the half-frame a polygon may overhang before it is clipped
RASTERS = ("numba", "pil")  # the compiled path, and PIL's own (the reference)
# The compiled path reads RGBX pixels as little-endian uint32s.
DEFAULT_RASTER = "numba" if sys.byteorder == "little" else "pil"


def grass_squares() -> np.ndarray:
    """The grass patches of CarRacing's ``_render_road``: (400, 4, 2) world quads."""
    cells = np.arange(-20, 20, 2, dtype=np.float64) * GRASS_DIM
    gx, gy = np.meshgrid(cells, cells, indexing="ij")
    corner = np.stack([gx.ravel(), gy.ravel()], -1)[:, None, :]
    unit = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [1.0, 1.0]]) * GRASS_DIM
    return corner + unit[None]


_GRASS = grass_squares()  # covers CarRacing's playfield, [-PLAYFIELD, PLAYFIELD]²


def _reduce_is_exact(s: int) -> bool:
    """Whether PIL's ``Image.reduce(s)`` gives the exact rounded mean of each s × s block
    (``(sum + s²/2) // s²``), checked on a random probe: its fixed-point division is exact
    where s² is a power of two, off by one elsewhere; checked, not assumed, per Pillow."""
    if s < 2:
        return False
    probe = np.random.default_rng(0).integers(0, 256, (4 * s, 4 * s, 3), dtype=np.uint8)
    blocks = probe.reshape(4, s, 4, s, 3).astype(np.int64).sum((1, 3))
    exact = (blocks + (s * s) // 2) // (s * s)
    return bool(np.array_equal(np.asarray(Image.fromarray(probe).reduce(s)), exact))


def _color(value: Any) -> tuple[int, int, int]:
    # CarRacing draws with int(c) per channel (truncation); do the same.
    rgb = np.clip(np.asarray(value, dtype=np.float64).reshape(-1)[:3], 0, 255)
    return int(rgb[0]), int(rgb[1]), int(rgb[2])


def _clip(poly: list[tuple[float, float, float]], planes: list[tuple[float, ...]]) -> list:
    """Sutherland–Hodgman: clip a convex polygon (camera coordinates) to a·v ≥ d planes.

    Unrolled over the three coordinates (a generator per vertex cost twice as much); the
    arithmetic is the textbook one, term for term."""
    for a, b, c, d in planes:
        if not poly:
            break
        side = [a * x + b * y + c * z - d for x, y, z in poly]
        if min(side) >= 0:  # wholly inside this plane: the loop below would copy it
            continue
        out = []
        px, py, pz = poly[-1]
        prev_in = side[-1]
        for cur, cur_in in zip(poly, side, strict=True):
            if (cur_in >= 0) != (prev_in >= 0):
                t = prev_in / (prev_in - cur_in)
                qx, qy, qz = cur
                out.append((px + t * (qx - px), py + t * (qy - py), pz + t * (qz - pz)))
            if cur_in >= 0:
                out.append(cur)
            (px, py, pz), prev_in = cur, cur_in
        poly = out
    return poly


def _shared_colours(road_poly: list) -> tuple[np.ndarray, np.ndarray] | None:
    """(table, polygon of each row) where every colour of ``road_poly`` that can change in
    place is a row of one (M, 3) float64 array (``table``) and the others are tuples, as
    :class:`gazedrive.sim.env.WorldOnlyCarRacing` lays out its tile colours; else None
    (the colours are then re-read entry by entry every frame)."""
    table, rows, polygons = None, [], []
    for i, (_, c) in enumerate(road_poly):
        if isinstance(c, tuple):
            continue
        if not isinstance(c, np.ndarray) or c.shape != (3,) or c.base is None:
            return None
        table = c.base if table is None else table
        if c.base is not table:
            return None
        rows.append(c.__array_interface__["data"][0])
        polygons.append(i)
    if table is None or table.dtype != np.float64 or table.shape != (len(rows), 3):
        return None
    if not table.flags.c_contiguous:
        return None
    offsets = (np.asarray(rows) - table.__array_interface__["data"][0]) // table.strides[0]
    if sorted(offsets.tolist()) != list(range(len(rows))):
        return None
    by_row = np.empty(len(rows), np.int64)
    by_row[offsets] = polygons
    return table, by_row


def _rgbx(rgb: tuple[int, int, int]) -> int:
    """An RGB colour as the uint32 of its RGBX bytes in memory (little- or big-endian)."""
    return int(np.frombuffer(bytes([*rgb, 255]), np.uint32)[0])


class PinholeGround(Protocol):
    """What the renderer reads of its camera: a :class:`~gazedrive.sim.hood_camera.HoodCamera`.

    Typed here so that this module needs nothing from :mod:`gazedrive.sim.hood_camera`, which
    imports it.
    """

    width: int
    height: int
    near: float
    far: float
    eye_height: float

    @property
    def pitch(self) -> float: ...

    @property
    def focal_px(self) -> float: ...

    @property
    def center(self) -> tuple[float, float]: ...

    @property
    def horizon_row(self) -> float: ...

    def to_camera(self, points: np.ndarray, car_xy: Any, heading: float) -> np.ndarray: ...

    def eye_position(self, car_xy: Any, heading: float) -> np.ndarray: ...


class HoodRenderer:
    """Renders uint8 (H, W, 3) hood frames for a :class:`~gazedrive.sim.hood_camera.HoodCamera`.

    Cheap to call every step: the world's polygons are converted to arrays once per track
    (cached on the ``road_poly`` list and colours) and the sky/ground background once per
    ground colour.
    """

    def __init__(
        self, camera: PinholeGround, supersample: int = 4, raster: str = DEFAULT_RASTER
    ) -> None:
        if supersample < 1:
            raise ValueError(f"supersample must be ≥ 1, got {supersample}")
        if raster not in RASTERS:
            raise ValueError(f"raster must be one of {', '.join(RASTERS)}, got {raster!r}")
        self.camera = camera
        self.supersample = int(supersample)
        self.raster = raster
        s = self.supersample
        # The compiled path's canvas and frame: drawn into in place, frame after frame.
        self._canvas = np.zeros((camera.height * s, camera.width * s), np.uint32)  # RGBX
        self._frame = np.zeros((camera.height, camera.width, 3), np.uint8)
        self._colors = np.zeros(0, np.uint32)  # each polygon's RGBX fill, for the compiled path
        self._image = Image.new("RGB", (camera.width * s, camera.height * s))
        # PIL's core drawing object: ImageDraw.polygon(xy, fill) is this call plus a colour
        # lookup and argument checks per polygon, about half the cost of drawing a frame.
        self._core = ImageDraw.Draw(self._image).draw
        self._exact_reduce = _reduce_is_exact(s)
        self._backgrounds: dict[tuple[int, int, int], Image.Image] = {}
        self._background_arrays: dict[tuple[int, int, int], np.ndarray] = {}
        self._world_key: tuple | None = None
        self._world_ref: list | None = None
        self._entries: list = []  # the loaded road_poly's entries, to spot the ones replaced
        self._quads = np.zeros((0, 4, 2))
        self._inks: list[int] = []  # the core's ink of each polygon's colour
        self._raw_colors = np.zeros((0, 3))
        # The world's changeable colours as one array, when laid out so (_shared_colours).
        self._shared: tuple[np.ndarray, np.ndarray] | None = None
        self._shared_seen: np.ndarray | None = None
        k_side = (camera.width / 2) / camera.focal_px * (1 + GUARD)
        k_bottom = (camera.height / 2) / camera.focal_px * (1 + GUARD)
        self._k_side, self._k_bottom = k_side, k_bottom
        self._planes = [
            (0.0, 0.0, 1.0, camera.near),  # z ≥ near
            (-1.0, 0.0, k_side, 0.0),  # x ≤ k z (right edge + guard)
            (1.0, 0.0, k_side, 0.0),  # x ≥ −k z (left edge + guard)
            (0.0, -1.0, k_bottom, 0.0),  # y ≤ k z (bottom edge + guard)
        ]
        self._plane_array = np.array(self._planes, np.float64)
        # The camera's constants in the compiled path's order (see hood_raster.draw_frame),
        # computed as HoodCamera.to_camera and _draw_polygons compute them.
        self._lens: np.ndarray | None = None

    # ----- entry points -----------------------------------------------------------------
    def render(
        self,
        source: Any,
        bg_color: Any = None,
        grass_color: Any = None,
        car_xy: Any = None,
        heading: float | None = None,
    ) -> np.ndarray:
        """``render(env)`` reads the world and the car pose from a CarRacing env (wrapped or
        unwrapped; pass ``car_xy`` / ``heading`` to override the pose), and
        ``render(road_poly, bg_color, grass_color, car_xy, heading)`` draws a given world."""
        env = getattr(source, "unwrapped", source)
        if hasattr(env, "road_poly"):
            if getattr(env, "car", None) is None:
                raise ValueError("the CarRacing env has no car yet: call env.reset() first")
            hull = env.car.hull
            xy = car_xy if car_xy is not None else (hull.position[0], hull.position[1])
            h = heading if heading is not None else hull.angle
            # A recoloured sky (gazedrive.sim.shifts' colors) rides on the env, as CarRacing's
            # own colours do; absent, the sky is SKY_TOP .. SKY_HORIZON.
            sky = getattr(env, "sky_colors", None)
            return self.render_world(env.road_poly, env.bg_color, env.grass_color, xy, h, sky)
        if bg_color is None or grass_color is None or car_xy is None or heading is None:
            raise ValueError(
                "render(road_poly, bg_color, grass_color, car_xy, heading) needs all five "
                "arguments when it is not given a CarRacing env"
            )
        return self.render_world(source, bg_color, grass_color, car_xy, heading)

    def render_world(
        self,
        road_poly: list,
        bg_color: Any,
        grass_color: Any,
        car_xy: Any,
        heading: float,
        sky: tuple[Any, Any] | None = None,
    ) -> np.ndarray:
        """Draw the world ``road_poly`` (list of (4 world points, colour)) seen from the pose;
        ``sky``: (top, horizon) colours of the sky's gradient (default SKY_TOP, SKY_HORIZON)."""
        cam = self.camera
        self._load_world(road_poly, grass_color)
        bg = _color(bg_color)
        key = bg if sky is None else (bg, _color(sky[0]), _color(sky[1]))
        if self.raster == "numba":
            return self._draw_compiled(key, car_xy, float(heading))
        self._image.paste(self._background(key))
        if len(self._quads):
            self._draw_polygons(cam.to_camera(self._quads, car_xy, float(heading)))
        return self._downsample()

    def supersampled(self) -> np.ndarray:
        """The last frame's supersampled image (H·s, W·s, 3) uint8, before the block means."""
        if self.raster == "numba":
            return self._canvas.view(np.uint8).reshape(*self._canvas.shape, 4)[..., :3].copy()
        return np.array(self._image)

    def _draw_compiled(self, bg: tuple, car_xy: Any, heading: float) -> np.ndarray:
        from gazedrive.sim.hood_raster import draw_frame  # numba compiles on first use

        cam = self.camera
        if self._lens is None:
            sp, cp = math.sin(cam.pitch), math.cos(cam.pitch)
            cx, cy = cam.center
            near_far = (cam.near, cam.far)
            guards = (self._k_side, self._k_bottom)
            lens = [cam.eye_height, sp, cp, *near_far, *guards, cam.focal_px, cx, cy]
            self._lens = np.array(lens, np.float64)
        eye = cam.eye_position(car_xy, heading)
        pose = np.array([eye[0], eye[1], math.sin(heading), math.cos(heading)], np.float64)
        background = self._background_arrays.get(bg)
        if background is None:  # np.asarray(image) copies it: keep the array too
            rgb = np.array(self._background(bg))
            background = np.ascontiguousarray(
                np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
            )
            background = background.view(np.uint32)[..., 0]
            if len(self._background_arrays) > 16:
                self._background_arrays.clear()
            self._background_arrays[bg] = background
        draw_frame(
            self._quads,
            self._colors,
            background,
            self._canvas,
            self._frame,
            pose,
            self._lens,
            self._plane_array,
            self.supersample,
        )
        return self._frame.copy()

    def _downsample(self) -> np.ndarray:
        """Mean of each s × s block, rounded: exact integer arithmetic, so deterministic."""
        cam, s = self.camera, self.supersample
        w, h = cam.width, cam.height
        if s == 1:
            return np.array(self._image)
        if self._exact_reduce:  # PIL's box reduction, in C: the same rounded means
            return np.array(self._image.reduce(s))
        pixels = np.asarray(self._image)  # (H·s, W·s, 3) uint8, read-only
        # Slice-and-add beats ndarray.sum over two strided axes by about 10× here.
        rows = pixels.reshape(h, s, w * s * 3)
        acc = rows[:, 0].astype(np.uint16)
        for k in range(1, s):
            acc += rows[:, k]
        cols = acc.reshape(h, w, s, 3)
        total = cols[:, :, 0].copy()
        for k in range(1, s):
            total += cols[:, :, k]
        return ((total + (s * s) // 2) // (s * s)).astype(np.uint8)

    # ----- internals --------------------------------------------------------------------
    def _load_world(self, road_poly: list, grass_color: Any) -> None:
        key = (len(road_poly), _color(grass_color))
        if road_poly is not self._world_ref and key == self._world_key:
            self._move_static(road_poly)  # a moved quad or two: no full reload
        if road_poly is not self._world_ref or key != self._world_key:
            quads = [_GRASS]
            if len(road_poly):
                verts = np.asarray([np.asarray(v, dtype=np.float64) for v, _ in road_poly])
                if verts.ndim != 3 or verts.shape[1:] != (4, 2):
                    raise ValueError(
                        "road_poly must hold quads: (4 world points, colour) per entry; "
                        f"got vertices shaped {verts.shape[1:]}"
                    )
                quads.append(verts)
            self._quads = np.concatenate(quads, 0)
            self._inks = [self._ink(_color(grass_color))] * len(_GRASS) + [0] * len(road_poly)
            self._colors = np.zeros(len(self._quads), np.uint32)
            self._colors[: len(_GRASS)] = _rgbx(_color(grass_color))
            self._raw_colors = np.full((len(road_poly), 3), np.nan)
            self._world_ref, self._world_key = road_poly, key
            self._entries = list(road_poly)
            self._shared = _shared_colours(road_poly)
            self._shared_seen = None
        if self._shared is not None and self._shared_seen is not None:
            # Only the rows of the one shared array can change: compare it whole (µs).
            table, polygons = self._shared
            changed_rows = np.flatnonzero((table != self._shared_seen).any(1))
            for row in changed_rows.tolist():
                self._repaint(len(_GRASS) + int(polygons[row]), table[row])
            self._shared_seen = table.copy()
        elif len(road_poly):
            # CarRacing repaints a tile in place (tile.color[:] = road_color) when the car
            # first drives over it, so the colours are re-read every frame (~0.1 ms).
            raw = np.asarray([c for _, c in road_poly], dtype=np.float64).reshape(-1, 3)
            changed = np.flatnonzero((raw != self._raw_colors).any(1))
            if len(changed):
                base = len(_GRASS)
                for i in changed.tolist():
                    rgb = _color(raw[i])
                    self._inks[base + i] = self._ink(rgb)
                    self._colors[base + i] = _rgbx(rgb)
                self._raw_colors = raw
            if self._shared is not None:
                self._shared_seen = self._shared[0].copy()

    def _move_static(self, road_poly: list) -> None:
        """Take a new ``road_poly`` list that differs from the loaded one only in entries of
        constant (tuple) colour — the quads :mod:`gazedrive.sim.shifts` moves each step — by
        updating those entries alone; anything else is left to the full reload."""
        old = self._entries
        changed = [i for i, (a, b) in enumerate(zip(road_poly, old, strict=True)) if a is not b]
        if len(changed) > len(road_poly) // 4 or any(
            not isinstance(road_poly[i][1], tuple) or not isinstance(old[i][1], tuple)
            for i in changed
        ):
            return
        verts = np.asarray([np.asarray(road_poly[i][0], np.float64) for i in changed])
        if len(changed) and verts.shape[1:] != (4, 2):
            return
        base = len(_GRASS)
        for j, i in enumerate(changed):
            self._quads[base + i] = verts[j]
            self._repaint(base + i, np.asarray(road_poly[i][1], np.float64))
            self._raw_colors[i] = np.asarray(road_poly[i][1], np.float64)
        self._world_ref = road_poly
        self._entries = list(road_poly)

    def _repaint(self, polygon: int, value: np.ndarray) -> None:
        rgb = _color(value)
        self._inks[polygon] = self._ink(rgb)
        self._colors[polygon] = _rgbx(rgb)

    def _ink(self, rgb: tuple[int, int, int]) -> int:
        return self._core.draw_ink(rgb)

    def _background(self, key: tuple) -> Image.Image:
        """The sky and ground fill for ``key``: the ground colour, or (ground, sky top, sky
        horizon) for a recoloured sky."""
        image_bg = self._backgrounds.get(key)
        if image_bg is not None:
            return image_bg
        bg, top, low = (key, SKY_TOP, SKY_HORIZON) if isinstance(key[0], int) else key
        top, low = np.asarray(top, dtype=np.float64), np.asarray(low, dtype=np.float64)
        cam, s = self.camera, self.supersample
        rows = (np.arange(cam.height * s) + 0.5) / s  # row centres in frame pixels
        horizon = cam.horizon_row
        lift = np.clip(1.0 - rows / max(horizon, 1e-9), 0.0, 1.0)[:, None]  # 1 at top
        sky = low + (top - low) * lift
        column = np.where((rows > horizon)[:, None], np.asarray(bg, dtype=np.float64), sky)
        image = np.broadcast_to(column[:, None], (cam.height * s, cam.width * s, 3))
        image_bg = Image.fromarray(np.ascontiguousarray(image.astype(np.uint8)))
        if len(self._backgrounds) > 16:  # domain-randomised colours: keep the cache small
            self._backgrounds.clear()
        self._backgrounds[key] = image_bg
        return image_bg

    def _draw_polygons(self, cam_xyz: np.ndarray) -> None:
        cam, s = self.camera, self.supersample
        x, y, z = cam_xyz[..., 0], cam_xyz[..., 1], cam_xyz[..., 2]
        ks, kb = self._k_side * z, self._k_bottom * z
        culled = (
            (z < cam.near).all(1)
            | (x > ks).all(1)
            | (x < -ks).all(1)
            | (y > kb).all(1)
            | (z.min(1) > cam.far)
        )
        inside = ((z >= cam.near) & (np.abs(x) <= ks) & (y <= kb)).all(1)
        keep = np.flatnonzero(~culled)
        if not len(keep):
            return
        f = cam.focal_px
        cx, cy = cam.center
        zk = np.maximum(z[keep], cam.near)
        pix = np.stack([(cx + f * x[keep] / zk) * s, (cy + f * y[keep] / zk) * s], -1)
        # Flat [x0, y0, x1, y1, ...] lists: the core reads them as it reads point pairs.
        flat = pix.reshape(len(keep), -1).tolist()
        inside_k = inside[keep].tolist()
        inks = self._inks
        draw = self._core.draw_polygon
        for j, i in enumerate(keep.tolist()):
            if inside_k[j]:
                draw(flat[j], inks[i], 1)
                continue
            clipped = _clip([tuple(v) for v in cam_xyz[i].tolist()], self._planes)
            if len(clipped) >= 3:
                pts = [((cx + f * px / pz) * s, (cy + f * py / pz) * s) for px, py, pz in clipped]
                draw(pts, inks[i], 1)
