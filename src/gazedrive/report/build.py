"""`gazedrive report RUN_DIR`: report.md and a self-contained report.html with figures.

Everything in it is computed: numbers from ``eval/results.json``, curves from each run's
``metrics.jsonl``, attention pictures from ``eval/samples.npz``. The summary states what
holds and what does not by the rule written beside it, not by hand.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gazedrive.data.reproduction import require_reproduction
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_write, read_json
from gazedrive.report.data_summary import data_lines
from gazedrive.report.document import Document
from gazedrive.report.result_sections import (
    closed_loop_section,
    offline_section,
    saliency_section,
)
from gazedrive.report.run_sections import (
    attention_section,
    best_drive,
    curves_section,
    dagger_section,
    intro,
    study_section,
)
from gazedrive.report.verdicts import summary_lines


def _load(root: Path) -> tuple[dict, dict]:
    path = root / "eval" / "results.json"
    if not path.is_file():
        require_reproduction(root, "report")  # a dataset or a run handed over by mistake
        raise GazedriveError(f"{path}: missing; run `gazedrive evaluate {root}` first")
    results = read_json(path, "the evaluation results")
    samples_path = root / "eval" / "samples.npz"
    samples = dict(np.load(samples_path, allow_pickle=False)) if samples_path.is_file() else {}
    return results, samples


def build_report(root: str | Path) -> Path:
    """Write ``root/report/report.md`` and ``report.html`` (figures in ``report/figures/``)."""
    root = Path(root)
    results, samples = _load(root)
    out = root / "report"
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    doc = Document("gazedrive reproduction report")
    intro(doc, root, results)
    doc.heading("Summary")
    doc.bullets([*data_lines(root / "data"), *summary_lines(results)])
    offline_section(doc, results, figures)
    saliency_section(doc, results)
    closed_loop_section(doc, results, figures)
    best_drive(doc, out)
    dagger_section(doc, root, figures)
    study_section(doc, root, figures)
    curves_section(doc, root, figures)
    if samples:
        attention_section(doc, samples, figures)
    atomic_write(out / "report.md", lambda p: p.write_text(doc.markdown(out)))
    atomic_write(out / "report.html", lambda p: p.write_text(doc.html()))
    return out / "report.html"
