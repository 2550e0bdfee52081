"""Re-render a recorded episode through the simulator, replaying its executed actions.

A recorded episode keeps its frames, not the world they were drawn from, so a visual shift
(:mod:`gazedrive.sim.shifts`) of a fake lane or of patches cannot be painted onto them
honestly. CarRacing is deterministic: reset on the episode's track seed and fed the actions
the car received (``exec_steer``, ``exec_gas``, ``exec_brake``), it drives the same drive
again, and the camera draws each state under the shift. The car's pose is compared with the
recorded one at every frame; a replay that departs from it (an episode recorded by another
simulator version, or edited) is refused rather than shown as if it were the same drive.
"""

from __future__ import annotations

import numpy as np

from gazedrive import constants
from gazedrive.errors import GazedriveError
from gazedrive.sim.cameras import CameraView

POSE_TOLERANCE = 1e-3  # world units and radians: float32 storage of the pose, with room


def replay_frames(
    camera: str,
    frame_size: int,
    seed: int,
    table,
    shift: tuple[str, ...] = (),
    where: str = "episode",
) -> np.ndarray:
    """The episode's frames (T, H, W, 3) drawn again under ``shift``: track ``seed``, the
    executed actions and the recorded pose of ``table`` (an episode's per-frame table);
    ``where`` names the episode in the error a departing replay raises."""
    actions = table[list(constants.EXECUTED_COLUMNS)].to_numpy(np.float32)
    pose = table[["x", "y", "heading"]].to_numpy(np.float64)
    view = CameraView(camera, frame_size, shift=tuple(shift))
    sim = view.simulator(max_steps=len(table) + 1)
    frames = []
    try:
        rendered = sim.reset(int(seed))
        for i in range(len(table)):
            car = sim.car_state()
            gap = np.abs(np.array([car.x, car.y, car.heading]) - pose[i]).max()
            if gap > POSE_TOLERANCE:
                raise GazedriveError(
                    f"{where}: replaying its actions on track {seed} departs from the recorded "
                    f"drive at frame {i} (pose off by {gap:.4g}); it cannot be re-rendered under "
                    "a shift (recorded with another simulator version?)"
                )
            frames.append(view.frame(sim, rendered))
            if i + 1 < len(table):
                rendered = sim.step(actions[i]).frame
    finally:
        sim.close()
    return np.stack(frames)
