"""The hood camera: geometry worked by hand, and frames checked against the real simulator."""

from __future__ import annotations

import math
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np
import pytest
from gymnasium.envs.box2d.car_racing import GRASS_DIM, TRACK_WIDTH

from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.hood_camera import HoodCamera, HoodRenderer, render_hood
from gazedrive.sim.oracle import PurePursuitOracle

BG = (102, 204, 102)  # CarRacing's default field and grass colours
GRASS = (102, 230, 102)
ROAD = (102, 102, 102)


def is_road(pixels: np.ndarray) -> np.ndarray:
    """Road tiles are grey (102..107 per channel, three shades); allow antialiasing slack."""
    p = pixels.astype(int)
    return (p.min(-1) >= 95) & (p.max(-1) <= 115) & (p.max(-1) - p.min(-1) <= 8)


def straight_road(x0: float = -TRACK_WIDTH, x1: float = TRACK_WIDTH, length: float = 2000.0):
    """A road along +y in 10-unit tiles, as a road_poly list (vertices, colour)."""
    ys = np.arange(-50.0, length, 10.0)
    return [([(x0, y), (x1, y), (x1, y + 10), (x0, y + 10)], ROAD) for y in ys]


CHECKED = (0, 150, 299)  # frames whose world is kept for the ground-truth comparison


@pytest.fixture(scope="module")
def drive():
    """300 oracle steps on seed 3: pose and hood frame of each, and the world at CHECKED
    (CarRacing repaints a tile in place when the car first drives over it)."""
    camera = HoodCamera()
    renderer = HoodRenderer(camera)
    sim = CarRacingSimulator(max_steps=400)
    sim.reset(3)
    oracle = PurePursuitOracle(sim.track())
    env = sim.env.unwrapped
    poses, frames, worlds = [], [], {}
    for k in range(300):
        sim.step(oracle.act(sim.car_state()).action)
        state = sim.car_state()
        poses.append((state.x, state.y, state.heading))
        frames.append(renderer.render(env))
        if k in CHECKED:
            road_poly = [(list(v), np.array(c, dtype=float)) for v, c in env.road_poly]
            worlds[k] = (road_poly, env.bg_color.copy(), env.grass_color.copy())
    track = sim.track()
    sim.close()
    return camera, renderer, np.array(poses), np.stack(frames), track, worlds


# ----- geometry worked by hand ----------------------------------------------------------
def test_project_worked_by_hand():
    # Level camera (pitch 0), hfov 90° → f = 48 px at 96 wide; eye 2 above the ground,
    # 1 unit ahead of the hull centre. Car at (10, 20) with heading π/2 faces (−1, 0) and
    # its right is (0, 1), so the eye is at (9, 20). A point 8 ahead and 4 to the right is
    # (1, 24): col = 48 + 48·4/8 = 72, row = 48 + 48·2/8 = 60.
    cam = HoodCamera(96, 96, eye_height=2.0, forward_offset=1.0, pitch_deg=0.0, hfov_deg=90.0)
    assert cam.focal_px == pytest.approx(48.0)
    pix = cam.project(np.array([[1.0, 24.0], [1.0, 16.0]]), (10.0, 20.0), math.pi / 2)
    np.testing.assert_allclose(pix, [[72.0, 60.0], [24.0, 60.0]], atol=1e-9)
    back = cam.unproject(pix, (10.0, 20.0), math.pi / 2)
    np.testing.assert_allclose(back, [[1.0, 24.0], [1.0, 16.0]], atol=1e-9)


def test_horizon_row_matches_pitch():
    # hfov 90° at 96 px: f = 48. Pitch atan(1/4): horizon = cy − f·tan p = 48 − 48/4 = 36.
    cam = HoodCamera(96, 96, pitch_deg=math.degrees(math.atan(0.25)), hfov_deg=90.0)
    assert cam.horizon_row == pytest.approx(36.0)
    # The default camera: f = 48 / tan 37.5° = 62.555, horizon = 48 − 62.555·tan 10° = 36.970.
    assert HoodCamera().horizon_row == pytest.approx(36.970, abs=1e-3)
    # A ground point very far ahead projects onto the horizon row, on the centre column.
    far = cam.project(np.array([0.0, 1e7]), (0.0, 0.0), 0.0)
    np.testing.assert_allclose(far, [48.0, 36.0], atol=1e-4)
    # An empty world renders sky strictly above row 36 and ground from row 36 on.
    frame = HoodRenderer(cam).render([], BG, BG, (0.0, 0.0), 0.0)  # grass = field colour
    sky, ground = frame[:36].astype(int), frame[36:].astype(int)
    assert np.all(sky[..., 2] > sky[..., 0] + 20)  # blue above
    assert np.all(ground == np.array(BG))


def test_points_behind_the_camera_are_nan():
    cam = HoodCamera()
    heading = 0.4
    fwd = np.array([-math.sin(heading), math.cos(heading)])
    eye = cam.eye_position((5.0, -3.0), heading)
    pts = eye + np.outer([-10.0, -1.0, 0.0, 5.0], fwd)  # behind, behind, under the eye, ahead
    pix = cam.project(pts, (5.0, -3.0), heading)
    assert np.isnan(pix[:2]).all() and np.isfinite(pix[2:]).all()
    # Pitched down 10°, the ground under the eye is in front of the camera plane
    # (depth H·sin p = 2.5·0.174 = 0.43 > near) but far below the frame.
    assert cam.depth(pts[2], (5.0, -3.0), heading) == pytest.approx(0.43412, abs=1e-4)
    assert pix[2, 1] > 400
    assert cam.in_view(pix).tolist() == [False, False, False, True]
    # Pixels on or above the horizon see no ground.
    above = cam.unproject(np.array([[48.0, cam.horizon_row - 1.0], [10.0, 0.0]]), (0, 0), 0.0)
    assert np.isnan(above).all()
    assert cam.hud_rows == 0


def test_project_unproject_round_trip():
    cam = HoodCamera(227, 227)
    rng = np.random.default_rng(0)
    pix = np.stack([rng.uniform(0, 227, 500), rng.uniform(cam.horizon_row + 1, 227, 500)], -1)
    world = cam.unproject(pix, (30.0, -40.0), 2.0)
    np.testing.assert_allclose(cam.project(world, (30.0, -40.0), 2.0, zoom=99.0), pix, atol=1e-8)


# ----- rendering a synthetic world ------------------------------------------------------
def road_fraction(frame: np.ndarray) -> np.ndarray:
    """Per pixel, how much of it is road (green 102) vs field (green 204), from 0 to 1."""
    return np.clip((BG[1] - frame[..., 1].astype(float)) / (BG[1] - ROAD[1]), 0.0, 1.0)


def test_straight_road_edges_meet_at_the_vanishing_point():
    # A high, wide camera and an 8-unit road keep both edges in the frame over many rows.
    cam = HoodCamera(227, 227, eye_height=3.0, hfov_deg=90.0)
    frame = HoodRenderer(cam).render(straight_road(-4.0, 4.0), BG, BG, (1.0, 0.0), 0.0)
    road = road_fraction(frame)
    # Sub-pixel edges from the antialiased coverage: the left edge sits after the field
    # pixels on the left, the right edge before those on the right.
    half = cam.width // 2
    left = (1.0 - road[:, :half]).sum(1)
    right = cam.width - (1.0 - road[:, half:]).sum(1)
    rows = np.arange(cam.height) + 0.5
    use = (rows > cam.horizon_row + 6) & (left > 1) & (right < cam.width - 1)
    assert use.sum() > 40, "the road's edges should be inside the frame over many rows"
    (a_l, b_l), (a_r, b_r) = (
        np.polyfit(rows[use], left[use], 1),
        np.polyfit(rows[use], right[use], 1),
    )
    row_meet = (b_r - b_l) / (a_l - a_r)
    col_meet = a_l * row_meet + b_l
    # The car is 1 unit right of the road's centre, so the road is asymmetric in the frame,
    # but lines parallel to the view axis vanish at (cx, horizon) all the same.
    assert abs(a_l) > 0.5 and abs(a_r) > 0.5 and a_l * a_r < 0
    assert row_meet == pytest.approx(cam.horizon_row, abs=0.3)  # measured: 0.14 px off
    assert col_meet == pytest.approx(cam.width / 2, abs=0.3)  # measured: 0.05 px off


@pytest.mark.parametrize("edge_row", [52.3, 60.0, 71.75, 88.5])
def test_far_edge_of_a_tile_lands_on_its_projected_row(edge_row):
    # A tile whose far edge is square to the view axis: that edge is a horizontal line in
    # the frame at the row project() gives. Measured from the antialiased coverage of each
    # column (rows of road below the edge), it must be within 1/s px: the rasteriser rounds
    # vertices to the sub-pixel grid and fills inclusively (s = supersample = 4).
    cam = HoodCamera()
    far_y = cam.unproject(np.array([48.0, edge_row]), (0.0, 0.0), 0.0)[1]
    assert cam.project(np.array([0.0, far_y]), (0.0, 0.0), 0.0)[1] == pytest.approx(edge_row)
    tile = [([(-60.0, -10.0), (60.0, -10.0), (60.0, far_y), (-60.0, far_y)], ROAD)]
    renderer = HoodRenderer(cam)
    frame = renderer.render(tile, BG, BG, (0.0, 0.0), 0.0)
    below = int(cam.horizon_row) + 2  # skip the sky, whose green also reads as "road"
    road_rows = road_fraction(frame[below:]).sum(0)  # per column
    np.testing.assert_allclose(road_rows, cam.height - edge_row, atol=1 / renderer.supersample)


def lattice_quads() -> list:
    """CarRacing's grass squares (its _render_road loop), rebuilt here from its constants."""
    g = GRASS_DIM
    return [
        [(g * x + g, g * y), (g * x, g * y), (g * x, g * y + g), (g * x + g, g * y + g)]
        for x in range(-20, 20, 2)
        for y in range(-20, 20, 2)
    ]


def _inside(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(K, P, 2) points inside (K, 4, 2) convex quads (either winding) → (K, P)."""
    edge = np.roll(quads, -1, 1) - quads  # (K, 4, 2)
    rel = points[:, None, :, :] - quads[:, :, None, :]  # (K, 4, P, 2)
    cross = edge[:, :, None, 0] * rel[..., 1] - edge[:, :, None, 1] * rel[..., 0]
    return (cross >= 0).all(1) | (cross <= 0).all(1)


def _separated(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test for (K, 4, 2) convex quads a and b → (K,) True if disjoint."""
    edges = np.concatenate([np.roll(a, -1, 1) - a, np.roll(b, -1, 1) - b], 1)
    normals = np.stack([-edges[..., 1], edges[..., 0]], -1)  # (K, 8, 2)
    pa = np.einsum("kad,kpd->kap", normals, a)
    pb = np.einsum("kad,kpd->kap", normals, b)
    return ((pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))).any(-1)


def expected_colours(cam: HoodCamera, road_poly, bg, grass, car_xy, heading):
    """The exact colour of every pixel whose ground footprint lies in one colour region.

    A pixel's footprint is the ground seen through the square of ±1 px around its centre
    (half a pixel of slack beyond its own edges for the rasteriser's sub-pixel rounding);
    it is a convex quad, so each world polygon either contains it, misses it (separating
    axis) or straddles it. Pixels with a straddling polygon, a corner above the horizon or
    beyond the draw distance are left out (-1); the others get the colour of the last
    polygon containing them in CarRacing's layer order (field, grass, road_poly).
    """
    h, w = cam.height, cam.width
    c, r = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5, indexing="xy")
    offsets = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    corners = np.stack([c, r], -1).reshape(-1, 1, 2) + offsets  # (P, 4, 2)
    foot = cam.unproject(corners, car_xy, heading)
    ok = np.isfinite(foot).all((1, 2)) & (cam.depth(foot, car_xy, heading) <= cam.far).all(1)
    colour = np.full((h * w, 3), -1)
    colour[ok] = bg
    layers = [(q, grass) for q in lattice_quads()] + [(v, col) for v, col in road_poly]
    quads = np.array([q for q, _ in layers], dtype=float)
    cols = np.array([[int(v) for v in col] for _, col in layers])
    idx = np.flatnonzero(ok)
    lo, hi = foot[idx].min(1), foot[idx].max(1)  # (P, 2) footprint boxes
    qlo, qhi = quads.min(1), quads.max(1)
    for k in range(len(quads)):  # in layer order: later polygons paint over earlier ones
        near = np.flatnonzero((lo < qhi[k]).all(1) & (hi > qlo[k]).all(1))
        if not len(near):
            continue
        pix = idx[near]
        inside = _inside(foot[pix][None].reshape(1, -1, 2), quads[k][None])[0]
        inside = inside.reshape(-1, 4).all(1)
        apart = _separated(foot[pix], np.broadcast_to(quads[k], (len(pix), 4, 2)))
        colour[pix[inside]] = cols[k]
        colour[pix[~inside & ~apart]] = -1  # an edge crosses it: unknown unless painted over
    return colour.reshape(h, w, 3)


def check_against_ground_truth(cam, frame, road_poly, bg, grass, car_xy, heading) -> int:
    """Every pixel with a one-colour ground footprint must have exactly that colour."""
    expected = expected_colours(cam, road_poly, bg, grass, car_xy, heading)
    known = expected[..., 0] >= 0
    bad = known & (frame.astype(int) != expected).any(-1)
    where = np.argwhere(bad)[:5].tolist()
    assert not bad.any(), f"{bad.sum()} pixels differ from their ground colour, e.g. {where}"
    return int(known.sum())


def test_tile_straddling_the_camera_is_clipped_correctly():
    # One 40 × 40 tile under the car reaches behind the eye: it must be clipped at the near
    # plane, not dropped or folded over, so the ground in front of the car is road. A kerb
    # on it, ahead and to the right, must appear where the ground truth puts it.
    cam = HoodCamera()
    tile = [([(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)], ROAD)]
    kerb = [([(4.0, 9.0), (6.0, 9.0), (6.0, 13.0), (4.0, 13.0)], (255, 0, 0))]
    for heading, kerb_seen in ((0.0, True), (-0.5, True), (-2.0, False)):
        frame = HoodRenderer(cam).render(tile + kerb, BG, GRASS, (1.0, 0.5), heading)
        assert np.all(frame[-20:] == np.array(ROAD)), "rows in front of the car must be road"
        red = (frame[..., 0] > 200) & (frame[..., 1] < 50)
        assert red.any() == kerb_seen
        checked = check_against_ground_truth(
            cam, frame, tile + kerb, BG, GRASS, (1.0, 0.5), heading
        )
        assert checked > 0.4 * cam.width * cam.height


# ----- rendering the real simulator -----------------------------------------------------
def test_frames_match_the_world_they_draw(drive):
    camera, _, poses, frames, _, worlds = drive
    for k in CHECKED:
        road_poly, bg, grass = worlds[k]
        x, y, h = poses[k]
        checked = check_against_ground_truth(camera, frames[k], road_poly, bg, grass, (x, y), h)
        assert checked > 0.3 * camera.width * camera.height


def test_centre_line_lands_on_road_pixels(drive):
    camera, _, poses, frames, track, _ = drive
    centre = track[:, 2:4]
    # Cut-offs. Border: 2 px (antialiasing and the rasteriser's ±half-pixel edge blend at the
    # frame's edge). Distance: a road crossing the view sideways at depth z is about
    # f·H·(road width)/z² px tall; beyond the depth where that is 1.5 px the road is a
    # sub-pixel sliver near the horizon, and its centre pixel mixes grass in.
    z_max = math.sqrt(camera.focal_px * camera.eye_height * 2 * TRACK_WIDTH / 1.5)
    assert 35 < z_max < 40  # 37 units (7 car lengths) for the default camera
    hits = total = 0
    for (x, y, h), frame in zip(poses, frames, strict=True):
        pix = camera.project(centre, (x, y), h)
        depth = camera.depth(centre, (x, y), h)
        with np.errstate(invalid="ignore"):
            ok = (pix[:, 0] >= 2) & (pix[:, 0] < camera.width - 2)
            ok &= (pix[:, 1] >= 2) & (pix[:, 1] < camera.height - 2) & (depth <= z_max)
        cells = np.floor(pix[ok]).astype(int)
        hits += int(is_road(frame[cells[:, 1], cells[:, 0]]).sum())
        total += int(ok.sum())
    assert total > 1500, "the test needs many in-view centre points to mean anything"
    assert hits / total >= 0.99, f"{hits}/{total} centre points on road pixels"


def test_bottom_rows_are_road_when_the_car_is_on_the_road(drive):
    _, _, poses, frames, track, _ = drive
    near_centre = np.min(np.linalg.norm(track[None, :, 2:4] - poses[:, None, :2], axis=-1), 1)
    on_road = near_centre < 3.0
    assert on_road.sum() > 200
    assert np.all(is_road(frames[on_road, -8:]))


def test_frames_are_deterministic(drive):
    camera, renderer, poses, frames, _, worlds = drive
    road_poly, bg, grass = worlds[150]
    x, y, h = poses[150]
    again = renderer.render(road_poly, bg, grass, (x, y), h)
    fresh = HoodRenderer(camera).render(road_poly, bg, grass, (x, y), h)
    np.testing.assert_array_equal(again, frames[150])
    np.testing.assert_array_equal(fresh, frames[150])
    # A second run of the same seed gives the same frames, through render_hood too.
    sim = CarRacingSimulator(max_steps=100)
    sim.reset(3)
    oracle = PurePursuitOracle(sim.track())
    replay = []
    for _ in range(40):
        sim.step(oracle.act(sim.car_state()).action)
        replay.append(render_hood(sim.env.unwrapped, camera))
    sim.close()
    np.testing.assert_array_equal(np.stack(replay), frames[:40])
    assert frames.dtype == np.uint8 and frames.shape[1:] == (96, 96, 3)
    assert len({f.tobytes() for f in frames[:40:5]}) == 8  # the view moves


def test_any_frame_size():
    cam = HoodCamera(64, 48)
    frame = HoodRenderer(cam, supersample=3).render(straight_road(), BG, GRASS, (0.0, 0.0), 0.0)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert is_road(frame[-1]).all()
    with pytest.raises(ValueError, match="quads"):
        HoodRenderer(cam).render([([(0, 0), (1, 0), (1, 1)], ROAD)], BG, GRASS, (0, 0), 0.0)
    with pytest.raises(ValueError, match="needs all five"):
        HoodRenderer(cam).render(straight_road())


@pytest.mark.parametrize("supersample", [1, 2, 3, 4])
def test_frame_is_the_rounded_block_mean_of_the_supersampled_image(drive, supersample):
    # PIL's reduce() is used where it is exact (s² a power of two), numpy elsewhere: either
    # way the frame must be (sum + s²/2) // s² of each block of the drawn image.
    camera, _, poses, _, _, worlds = drive
    road_poly, bg, grass = worlds[150]
    x, y, h = poses[150]
    renderer = HoodRenderer(camera, supersample=supersample)
    frame = renderer.render(road_poly, bg, grass, (x, y), h)
    s = supersample
    big = renderer.supersampled().astype(np.int64)
    blocks = big.reshape(camera.height, s, camera.width, s, 3).sum((1, 3))
    np.testing.assert_array_equal(frame, (blocks + (s * s) // 2) // (s * s))


def test_core_polygon_fill_equals_imagedraw_polygon():
    # The renderer calls PIL's core with flat coordinates and a cached ink; the public
    # ImageDraw.polygon with point pairs and an RGB fill must paint the same pixels.
    from PIL import Image, ImageDraw

    rng = np.random.default_rng(0)
    fast, public = Image.new("RGB", (200, 160)), Image.new("RGB", (200, 160))
    core, draw = ImageDraw.Draw(fast).draw, ImageDraw.Draw(public)
    for _ in range(300):
        quad = rng.uniform(-40, 240, (4, 2))
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        core.draw_polygon(quad.reshape(-1).tolist(), core.draw_ink(colour), 1)
        draw.polygon([tuple(p) for p in quad.tolist()], fill=colour)
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(public))
