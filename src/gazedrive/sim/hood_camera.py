"""A first-person "hood camera" for the CarRacing world: geometry, projection, and a figure.

The paper recorded "frames from the front facing hood camera of the car"; CarRacing renders a
top-down chase view. :class:`HoodCamera` is a pinhole camera fixed to the car, looking along
the car's heading, a little above the ground and pitched slightly down. It offers the same
interface as :class:`gazedrive.sim.top_camera.TopDownCamera` (``project``, ``unproject``,
``in_view``, ``hud_rows``), so the synthetic gaze model and the saliency stages work
unchanged on hood frames. :mod:`gazedrive.sim.hood_render` draws the frames.

Geometry (world units are CarRacing's Box2D units: the road is 13.3 wide, the car about 5
long and 2.4 wide, so no single real-world scale fits both). The car at ``car_xy`` with
heading h faces f = (−sin h, cos h); its right is r = (cos h, sin h). The eye sits
``forward_offset`` units ahead of the hull's centre (on the bonnet, just ahead of the
cabin) and ``eye_height`` above the ground. For a ground point at forward distance F and
rightward offset R from the eye, the camera coordinates with the optical axis pitched down
by p are

    x = R,   y = H cos p − F sin p  (down),   z = F cos p + H sin p  (depth)

and the pixel is (col, row) = (cx + f·x/z, cy + f·y/z) with cx = W/2, cy = H_img/2 and
f = (W/2) / tan(hfov/2) (square pixels). As F → ∞ the row tends to cy − f·tan p: the horizon.
Pixel coordinates follow docs/FORMAT.md: pixel i spans [i, i + 1), so the frame's centre is
(W/2, H/2) and ``floor`` of a coordinate is the pixel it falls in.

Run ``python -m gazedrive.sim.hood_camera --figure out.png`` for hood frames beside the top-down
frames of the same moments.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gazedrive.sim.hood_render import HoodRenderer

__all__ = ["HoodCamera", "HoodRenderer", "comparison_figure", "render_hood"]


@dataclass(frozen=True)
class HoodCamera:
    """A pinhole camera on the car's bonnet, rendering ``width`` × ``height`` frames.

    ``pitch_deg`` (degrees, positive = looking down) and ``hfov_deg`` (horizontal field of
    view, degrees) are in degrees because people read and set them that way; the radian
    values are properties. ``near`` is the near plane (depth in world units): points closer
    than it project to NaN and polygons are clipped against it. ``far`` is the draw distance
    (depth): polygons entirely beyond it are not drawn (at 200 units the ground is 0.8 px
    below the horizon at 96 px: f·H / (z·cos p) rows).
    """

    width: int = 96
    height: int = 96
    eye_height: float = 2.5  # ≈ 1.3 m if the 13.3-unit road is a 7 m two-lane road
    forward_offset: float = 1.0  # ahead of the hull centre: on the bonnet, before the cabin
    pitch_deg: float = 10.0
    hfov_deg: float = 75.0
    near: float = 0.25
    far: float = 200.0

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"HoodCamera size must be positive, got {self.width}×{self.height}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"HoodCamera.hfov_deg must be in [1, 170], got {self.hfov_deg}")
        if not -45.0 < self.pitch_deg < 80.0:
            raise ValueError(f"HoodCamera.pitch_deg must be in (-45, 80), got {self.pitch_deg}")
        if self.eye_height <= 0:
            raise ValueError(f"HoodCamera.eye_height must be > 0, got {self.eye_height}")
        if not 0 < self.near < self.far:
            raise ValueError(f"HoodCamera needs 0 < near < far, got {self.near}, {self.far}")

    # ----- intrinsics -------------------------------------------------------------------
    @property
    def pitch(self) -> float:
        """Downward pitch in radians."""
        return math.radians(self.pitch_deg)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (the same across and down: square pixels)."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def center(self) -> tuple[float, float]:
        """Principal point (cx, cy): the frame's centre in continuous pixel coordinates."""
        return self.width / 2, self.height / 2

    @property
    def horizon_row(self) -> float:
        """Continuous row of the horizon (where the ground plane meets infinity)."""
        return self.height / 2 - self.focal_px * math.tan(self.pitch)

    @property
    def hud_rows(self) -> int:
        """The hood view draws no HUD (and no bonnet): nothing to mask."""
        return 0

    # ----- extrinsics -------------------------------------------------------------------
    def eye_position(self, car_xy: np.ndarray | tuple[float, float], heading: float) -> np.ndarray:
        """World (x, y) of the eye, ``forward_offset`` ahead of the hull centre."""
        forward = np.array([-math.sin(heading), math.cos(heading)])
        return np.asarray(car_xy, dtype=np.float64) + self.forward_offset * forward

    def to_camera(
        self, points: np.ndarray, car_xy: np.ndarray | tuple[float, float], heading: float
    ) -> np.ndarray:
        """Ground points (..., 2) → camera coordinates (..., 3): x right, y down, z depth."""
        points = np.asarray(points, dtype=np.float64)
        rel = points - self.eye_position(car_xy, heading)
        s, c = math.sin(heading), math.cos(heading)
        ahead = -rel[..., 0] * s + rel[..., 1] * c
        right = rel[..., 0] * c + rel[..., 1] * s
        sp, cp = math.sin(self.pitch), math.cos(self.pitch)
        h = self.eye_height
        return np.stack([right, h * cp - ahead * sp, ahead * cp + h * sp], -1)

    def camera_to_pixels(self, cam: np.ndarray) -> np.ndarray:
        """Camera coordinates (..., 3) → continuous (col, row); depth below ``near`` → NaN."""
        cam = np.asarray(cam, dtype=np.float64)
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z >= self.near, self.focal_px / z, np.nan)
        cx, cy = self.center
        return np.stack([cx + cam[..., 0] * inv, cy + cam[..., 1] * inv], -1)

    # ----- the TopDownCamera interface --------------------------------------------------
    def project(
        self,
        points: np.ndarray,
        car_xy: np.ndarray | tuple[float, float],
        heading: float,
        zoom: float | None = None,
    ) -> np.ndarray:
        """World ground points (..., 2) → continuous pixel (col, row), shape (..., 2).

        Points nearer than the near plane (behind the camera included) give NaN. ``zoom`` is
        accepted for interface compatibility with TopDownCamera and ignored.
        """
        del zoom
        return self.camera_to_pixels(self.to_camera(points, car_xy, heading))

    def depth(
        self, points: np.ndarray, car_xy: np.ndarray | tuple[float, float], heading: float
    ) -> np.ndarray:
        """Camera depth (along the optical axis, world units) of ground points (...,)."""
        return self.to_camera(points, car_xy, heading)[..., 2]

    def unproject(
        self,
        pixels: np.ndarray,
        car_xy: np.ndarray | tuple[float, float],
        heading: float,
        zoom: float | None = None,
    ) -> np.ndarray:
        """Continuous pixel (col, row) (..., 2) → the world ground point seen there (..., 2).

        Pixels on or above the horizon see no ground and give NaN.
        """
        del zoom
        pixels = np.asarray(pixels, dtype=np.float64)
        cx, cy = self.center
        x = (pixels[..., 0] - cx) / self.focal_px  # ray (x, y, 1) in camera coordinates
        y = (pixels[..., 1] - cy) / self.focal_px
        sp, cp = math.sin(self.pitch), math.cos(self.pitch)
        drop = sp + y * cp  # how fast the ray descends per unit depth
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(drop > 1e-12, self.eye_height / drop, np.nan)
        ahead = t * (cp - y * sp)
        right = t * x
        s, c = math.sin(heading), math.cos(heading)
        eye = self.eye_position(car_xy, heading)
        wx = eye[0] - ahead * s + right * c
        wy = eye[1] + ahead * c + right * s
        return np.stack([wx, wy], -1)

    def in_view(self, pixels: np.ndarray, exclude_hud: bool = True) -> np.ndarray:
        """Boolean mask of finite pixel coordinates inside the frame (there is no HUD)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        bottom = self.height - (self.hud_rows if exclude_hud else 0)
        with np.errstate(invalid="ignore"):
            return (
                (pixels[..., 0] >= 0)
                & (pixels[..., 0] < self.width)
                & (pixels[..., 1] >= 0)
                & (pixels[..., 1] < bottom)
            )


_RENDERERS: dict[HoodCamera, HoodRenderer] = {}


def render_hood(env_unwrapped: Any, camera: HoodCamera | None = None) -> np.ndarray:
    """One hood frame of a CarRacing env at its car's current pose (renderer cached per camera)."""
    if camera is None:
        camera = HoodCamera()
    renderer = _RENDERERS.get(camera)
    if renderer is None:
        renderer = _RENDERERS.setdefault(camera, HoodRenderer(camera))
    return renderer.render(env_unwrapped)


# ----- hood frames beside top-down frames ---------------------------------------------
def comparison_figure(
    path: str,
    seed: int = 0,
    moments: tuple[int, ...] = (60, 160, 260, 360),
    camera: HoodCamera | None = None,
    supersample: int = 4,
) -> None:
    """Drive the oracle on ``seed`` and write a PNG: top-down frame | hood frame per moment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gazedrive.io import atomic_path
    from gazedrive.sim.env import CarRacingSimulator
    from gazedrive.sim.oracles import make_oracle

    if camera is None:
        camera = HoodCamera()
    renderer = HoodRenderer(camera, supersample=supersample)
    sim = CarRacingSimulator(max_steps=max(moments) + 1)
    try:
        top = sim.reset(seed)
        oracle = make_oracle(sim.track())
        shots: list[tuple[int, np.ndarray, np.ndarray]] = []
        for step in range(max(moments) + 1):
            if step in moments:
                shots.append((step, top, renderer.render(sim.env.unwrapped)))
            top = sim.step(oracle.act(sim.car_state()).action).frame
    finally:
        sim.close()
    fig, axes = plt.subplots(2, len(shots), figsize=(2.6 * len(shots), 5.4), squeeze=False)
    for k, (step, top_frame, hood_frame) in enumerate(shots):
        for row, (image, label) in enumerate([(top_frame, "top-down"), (hood_frame, "hood")]):
            ax = axes[row, k]
            ax.imshow(image, interpolation="nearest")
            ax.set_title(f"{label}, step {step}", fontsize=9)
            ax.axis("off")
    fig.suptitle(f"CarRacing-v3 seed {seed}: top-down observation vs hood camera", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m gazedrive.sim.hood_camera",
        description="Write a PNG of hood-camera frames beside CarRacing's top-down frames.",
        epilog="example: python -m gazedrive.sim.hood_camera --figure hood_vs_top.png --seed 3",
    )
    parser.add_argument("--figure", required=True, help="PNG file to write")
    parser.add_argument("--seed", type=int, default=0, help="track seed (default 0)")
    parser.add_argument(
        "--moments", type=int, nargs="+", default=[60, 160, 260, 360], help="steps to show"
    )
    parser.add_argument("--size", type=int, default=96, help="hood frame width = height")
    args = parser.parse_args(argv)
    if args.size < 8 or any(m < 0 for m in args.moments):
        parser.error("--size must be ≥ 8 and --moments ≥ 0")
    camera = HoodCamera(args.size, args.size)
    comparison_figure(args.figure, args.seed, tuple(sorted(set(args.moments))), camera)
    print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
