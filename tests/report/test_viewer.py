"""`gazedrive view`: the page's contents, its errors, and the page (and the report) rendered
in headless Chromium, checked and photographed.

Chromium tests need Debian's ``chromium`` (``apt-get install -y --no-install-recommends
chromium``) and skip without it. ``GAZEDRIVE_SAVE_SCREENSHOTS=1`` also writes the
screenshots to docs/figures/ for the README.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gazedrive.cli import main
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.gaze.sync.dataset import latest_sync, load_sync
from gazedrive.report.build import build_report

CHROMIUM = Path("/usr/bin/chromium")
FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures"
needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="needs /usr/bin/chromium: apt-get install -y --no-install-recommends chromium",
)


@pytest.fixture(scope="module")
def gaze_dataset(tmp_path_factory) -> Path:
    """2 hood episodes × 100 frames with synthetic gaze, sync and saliency maps."""
    root = tmp_path_factory.mktemp("viewer") / "ds"
    steps = [
        ["collect", "--episodes", "2", "--max-steps", "100", "--camera", "hood"],
        ["gaze", "synth", str(root)],
        ["sync", str(root)],
        ["salmaps", str(root)],
    ]
    for argv in steps:
        argv = [*argv, "--no-progress"] + (["--out", str(root)] if argv[0] == "collect" else [])
        assert main(argv) == 0, argv
    return root


def page_data(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    found = re.search(
        r'<script type="application/json" id="viewer-data">(.*?)</script>', text, re.S
    )
    return json.loads(found.group(1))


def test_view_writes_one_self_contained_page(gaze_dataset, tmp_path, capsys):
    out = tmp_path / "page.html"
    assert main(["view", str(gaze_dataset), "--episode", "1", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    text = out.read_text(encoding="utf-8")
    # Nothing to fetch: no external scripts, styles, images or fonts.
    assert not re.search(r"""(src|href)=["']?(https?:|//)""", text)
    assert "<link" not in text and "@import" not in text
    assert [p.name for p in tmp_path.iterdir()] == ["page.html"]  # atomic: no leftovers
    data = page_data(out)
    assert data["episode"] == 1 and data["length"] == 100 and data["stride"] == 1
    assert len(data["frames"]) == len(data["maps"]) == 100
    assert all(f.startswith("data:image/png;base64,") for f in data["frames"])
    for name in ("steer", "gas", "brake", "speed"):
        assert len(data["traces"][name]) == 100
    # The gaze point is the synced one, frame for frame.
    synced = load_sync(gaze_dataset, latest_sync(gaze_dataset), 1)
    valid = synced["valid"].to_numpy()
    shown = np.array([np.nan if v is None else v for v in data["gaze"]["x"]])
    np.testing.assert_allclose(shown[valid], synced["x"].to_numpy()[valid], atol=0.006)
    assert np.isnan(shown[~valid]).all()
    # The maps are the salmaps folder's, decoded back from the page's PNGs.
    maps = SalmapsReader(gaze_dataset).load(1).maps
    png = base64.b64decode(data["maps"][50].split(",", 1)[1])
    np.testing.assert_allclose(
        np.asarray(Image.open(io.BytesIO(png))) / 255.0, maps[50].astype(float), atol=0.003
    )
    assert "salmaps/" in text and "sync/" in text and "lap_fraction" in text


def test_view_default_path_subsampling_and_no_gaze(gaze_dataset, tmp_path):
    plain = tmp_path / "plain"
    shutil.copytree(gaze_dataset, plain, ignore=shutil.ignore_patterns("gaze", "sync", "salmaps"))
    assert main(["view", str(plain), "--max-frames", "30"]) == 0
    page = plain / "view" / "ep_000000.html"
    data = page_data(page)
    assert data["stride"] == 4 and data["shown"][:3] == [0, 4, 8] and len(data["frames"]) == 25
    assert data["gaze"] is None and data["maps"] is None
    assert len(data["traces"]["steer"]) == 100  # the traces keep every frame
    assert "every 4th: 25 of 100" in page.read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["view", "{missing}"], "not a gazedrive dataset"),
        (["view", "{ds}", "--episode", "7"], "no episode 7; it has episodes 0, 1"),
        (["view", "{ds}", "--salmaps", "nohash"], "no salmaps folder matches 'nohash'"),
        (["view", "{ds}", "--sync", "nohash"], "no sync folder matches 'nohash'; have "),
    ],
)
def test_view_errors_are_one_line(gaze_dataset, tmp_path, capsys, argv, message):
    argv = [a.format(missing=tmp_path / "nope", ds=gaze_dataset) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and err.startswith("gazedrive view: error:")


# --- in a real browser -------------------------------------------------------------------


def chromium(url: str, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    """Headless Chromium that fetches nothing on its own (no updates, sync, or QUIC)."""
    cmd = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--user-data-dir={tmp / 'chromium-profile'}",
        "--enable-logging=stderr",
        "--virtual-time-budget=10000",
        *args,
        url,
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def console_lines(stderr: str) -> list[str]:
    # Chromium logs every console message and uncaught error of the page as ...:CONSOLE...
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def screenshot(url: str, tmp: Path, png: Path, size: str, save_as: str | None) -> np.ndarray:
    done = chromium(url, tmp, f"--screenshot={png}", f"--window-size={size}")
    assert console_lines(done.stderr) == []
    if save_as and os.environ.get("GAZEDRIVE_SAVE_SCREENSHOTS") == "1":
        FIGURES.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(png, FIGURES / save_as)
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def colourful_pixels(image: np.ndarray) -> int:
    """Pixels whose channels differ a lot: plot lines, bars, frames (not text or grey UI)."""
    return int(((image.max(-1) - image.min(-1)) > 60).sum())


@needs_chromium
def test_viewer_renders_in_headless_chromium(gaze_dataset, tmp_path):
    page = tmp_path / "page.html"
    assert main(["view", str(gaze_dataset), "--out", str(page)]) == 0
    url = page.as_uri() + "#frame=70"
    done = chromium(url, tmp_path, "--dump-dom")
    assert console_lines(done.stderr) == []
    found = re.search(r'<div id="status"([^>]*)>', done.stdout)
    status = dict(re.findall(r'data-([\w-]+)="([^"]*)"', found.group(1)))
    assert status["ready"] == "1", status
    assert status["errors"] == "0", status["error-messages"]
    assert status["canvas-nonblank"] == "1"
    assert int(status["traces"]) == 5 and int(status["trace-pixels"]) > 1000
    assert "frame 70 / 99" in done.stdout  # opened at the frame the address asked for
    image = screenshot(url, tmp_path, tmp_path / "viewer.png", "1280,1120", "viewer.png")
    assert image.shape == (1120, 1280, 3) and colourful_pixels(image) > 20_000
    # The gaze marker's cyan is drawn on the frame.
    cyan = (image[..., 0] < 60) & (image[..., 1] > 190) & (image[..., 2] > 210)
    assert cyan.sum() > 50


def fake_results_run(root: Path) -> Path:
    """The smallest eval/results.json the report builder reads (structure of `evaluate`'s)."""

    def ci(mean: float) -> dict:
        return {"mean": mean, "low": 0.9 * mean, "high": 1.1 * mean, "n": 3}

    metrics = ("NSS", "CC", "KLD", "SIM", "AUC-Judd")
    loop = ("reward", "lap_fraction", "off_road_fraction", "laps_finished")
    models = {"Model1": 0.08, "Model2": 0.1, "Model3": 0.07}
    results = {
        "seeds": [0, 1, 2],
        "paper_table1": {"Model1": 0.01369, "Model2": 0.01145, "Model3": 0.034},
        "offline": {
            "table": {
                m: {"ci": {k: ci(v) for k in ("mean", "steer", "gas", "brake")}}
                for m, v in models.items()
            },
            "paired": {"Model2 - Model1": ci(0.02), "Model3 - Model1": ci(-0.01)},
            "test_episodes": [4],
        },
        "saliency": {
            "models": {"RoadSal": {"ci": {k: ci(0.5) for k in (*metrics, "kept_fraction")}}},
            "baselines": {"uniform": dict.fromkeys(metrics, 0.2)},
            "frames": 12,
        },
        "closed_loop": {
            "drivers": {
                "Oracle": {"per_seed": [dict.fromkeys(loop, 1.0)]},
                **{m: {"ci": {k: ci(0.6) for k in loop}} for m in models},
            },
            "track_seeds": [900000],
            "max_steps": 40,
            "camera": "hood",
        },
    }
    (root / "eval").mkdir(parents=True)
    (root / "eval" / "results.json").write_text(json.dumps(results))
    return root


def check_report_page(report: Path, tmp: Path, save_as: str | None) -> None:
    done = chromium(report.as_uri(), tmp, "--dump-dom")
    assert console_lines(done.stderr) == []
    figures = report.read_text().count("data:image/png;base64,")
    assert done.stdout.count("<img") == figures >= 2 and "Table 1" in done.stdout
    image = screenshot(report.as_uri(), tmp, tmp / "report.png", "1100,1600", save_as)
    # Text alone is grey; the embedded bar charts are what brings colour to the page.
    assert colourful_pixels(image) > 5_000


@needs_chromium
def test_report_renders_in_headless_chromium(tmp_path):
    report = build_report(fake_results_run(tmp_path / "run"))
    # Made-up numbers: never the README's screenshot (that one comes from the slow test).
    check_report_page(report, tmp_path, save_as=None)


@needs_chromium
@pytest.mark.slow
def test_reproduced_report_renders_in_headless_chromium(tmp_path):
    out = tmp_path / "repro"
    assert main(["reproduce", "--scale", "test", "--out", str(out)]) == 0
    check_report_page(out / "report" / "report.html", tmp_path, save_as="report_screenshot.png")
