"""gazedrive: attention-guided behavioral cloning for autonomous driving.

Reproduces "Visual Attention for Behavioral Cloning in Autonomous Driving" (Pal, Mohandoss,
Mitra) end to end on Gymnasium's CarRacing: oracle driving, gaze, saliency maps, RoadSal,
AutoTaskSal and three behavioral-cloning drivers, compared offline and in closed loop.

Importing gazedrive registers its Gymnasium environments (``gazedrive/CarRacingHood-v0``,
``gazedrive/CarRacingTop-v0``) without importing gymnasium itself: when gymnasium is
already imported they are registered at once, otherwise as soon as it is (a one-shot
post-import hook), so ``import gazedrive, gymnasium; gymnasium.make(...)`` works and
``import gazedrive`` alone stays cheap.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from typing import Any

__version__ = "0.1.0"

ENV_ENTRY_POINT = "gazedrive.gaze.synth.online:make_env"
ENV_IDS = {"gazedrive/CarRacingHood-v0": "hood", "gazedrive/CarRacingTop-v0": "top"}


def register_envs() -> None:
    """Register gazedrive's environments with Gymnasium (safe to call again)."""
    from gymnasium.envs.registration import register, registry

    for env_id, camera in ENV_IDS.items():
        if env_id not in registry:
            # 1000 steps: CarRacing-v3's own limit and `gazedrive collect`'s default.
            register(
                id=env_id,
                entry_point=ENV_ENTRY_POINT,
                kwargs={"camera": camera},
                max_episode_steps=1000,
            )


class _RegisterAfterGymnasium:
    """A meta-path finder that lets ``gymnasium`` import normally, then registers the envs."""

    def __init__(self) -> None:
        self._searching = False

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "gymnasium" or self._searching:
            return None
        self._searching = True  # the lookup below asks every finder again, this one included
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self._searching = False
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            try:
                register_envs()
            except Exception as exc:  # never break `import gymnasium` for the user
                warnings.warn(
                    f"gazedrive: could not register its environments ({exc})", stacklevel=2
                )

        spec.loader.exec_module = exec_module  # this spec's own loader instance only
        return spec


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
