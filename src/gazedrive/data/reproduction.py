"""The folder a reproduction lives in, as ``evaluate``, ``report`` and ``study`` read it::

    ROOT/data/               the dataset (``collect`` → ``gaze`` → ``sync`` → ``salmaps``)
    ROOT/runs/seed_<n>/<model>/   the trained runs of each seed
    ROOT/eval/, ROOT/report/ what ``evaluate`` and ``report`` write

``gazedrive reproduce --out ROOT`` makes it; a user can assemble one by hand. The check
here runs first so that a dataset or a training run handed over by mistake is named as
such, not reported as a missing file two folders down.
"""

from __future__ import annotations

from pathlib import Path

from gazedrive.errors import GazedriveError

LAYOUT = "data/ holding the dataset and runs/seed_<n>/<model>/ the trained runs"


def require_reproduction(root: str | Path, verb: str) -> Path:
    """``root`` as a reproduction folder, or a one-line error saying what it is instead."""
    root = Path(root)
    missing = [name + "/" for name in ("data", "runs") if not (root / name).is_dir()]
    if root.is_dir() and not missing:
        return root
    if not root.exists():
        what = "no such folder"
    elif not root.is_dir():
        what = "a file, not a folder"
    elif (root / "meta" / "info.json").is_file():
        what = "a dataset, not a reproduction folder"
    elif (root / "weights.safetensors").is_file() or (root / "dagger.json").is_file():
        what = "a training run, not a reproduction folder"
    else:
        what = f"not a reproduction folder (no {' or '.join(missing)})"
    raise GazedriveError(
        f"{root}: {what}; {verb} takes a folder with {LAYOUT} (the --out of `gazedrive reproduce`)"
    )
