"""Eq. 1 and the central-bias crops, with numbers worked by hand."""

from __future__ import annotations

import math
import os
import zipfile

import numpy as np
import pytest

from fixtures.datasets import copy_dataset
from gazedrive.cli import main
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.maps.central_bias import (
    central_bias_crops,
    central_mask,
    corner_boxes,
    crop_resize,
    transform_points,
)
from gazedrive.gaze.maps.saliency import (
    SaliencyConfig,
    episode_maps,
    gaussian_maps,
    to_float16,
)

SIGMA96 = 96 * 20 / 227  # 8.45815 px


def test_eq1_peaks_at_the_gaze_point_and_is_exp_minus_half_one_sigma_away():
    # Gaze at the centre of pixel (col 10, row 20): (10.5, 20.5). sigma = 4 px.
    maps = gaussian_maps(np.array([[10.5, 20.5]]), 32, 32, sigma=4.0)
    assert maps.dtype == np.float16 and maps.shape == (1, 32, 32)
    assert maps[0, 20, 10] == 1.0 and maps[0].max() == 1.0
    assert np.unravel_index(maps[0].argmax(), (32, 32)) == (20, 10)
    # Pixel (col 14, row 20) is 4 px = one sigma to the right: exp(-1/2) = 0.60653.
    assert maps[0, 20, 14] == np.float16(math.exp(-0.5))
    assert maps[0, 24, 10] == np.float16(math.exp(-0.5))  # and one sigma down
    # Two sigma diagonally (8 px, 8 px): exp(-(64 + 64) / 32) = exp(-4).
    assert maps[0, 28, 18] == np.float16(math.exp(-4))


def test_paper_sigma_and_invalid_frames():
    assert SaliencyConfig().sigma(96) == pytest.approx(8.45815, abs=1e-5)
    maps = gaussian_maps(
        np.array([[48.0, 48.0], [np.nan, np.nan], [1.0, 2.0]]),
        96,
        96,
        SIGMA96,
        valid=np.array([True, True, False]),
    )
    assert maps[0].max() > 0.99 and not maps[1].any() and not maps[2].any()


def test_fast_float16_conversion_is_bit_identical_to_numpy():
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.random(1000), np.exp(-rng.uniform(0, 30, 5000)), [0.0, 1.0]])
    values = values.astype(np.float32)
    np.testing.assert_array_equal(
        to_float16(values).view(np.uint16), values.astype(np.float16).view(np.uint16)
    )


def test_crop_moves_a_central_gaze_point_out_of_the_central_square():
    # 96-px frame, sigma 8.45815: central square |g - 48| <= 8.458; the 4-sigma square
    # reaches 2 sigma = 16.916 px past the centre, so the tl crop is [0, 64.916]^2, scale
    # 96 / 64.916 = 1.47883, and the centre (48, 48) lands at 48 * 1.47883 = 70.984.
    boxes = corner_boxes(96, 96, SIGMA96)
    np.testing.assert_allclose(boxes[0], [0, 0, 64.91630, 64.91630], atol=1e-4)
    np.testing.assert_allclose(boxes[3], [31.08370, 31.08370, 96, 96], atol=1e-4)
    centre = np.array([48.0, 48.0])
    assert central_mask(centre[None], 96, 96, SIGMA96)[0]
    moved = np.array([transform_points(centre, box, 96, 96) for box in boxes])
    # tr: x = (48 - 31.0837) * 1.47883 = 25.016; bl and br mirror tl and tr.
    np.testing.assert_allclose(
        moved, [[70.984, 70.984], [25.016, 70.984], [70.984, 25.016], [25.016, 25.016]], atol=1e-3
    )
    assert not central_mask(moved, 96, 96, SIGMA96).any()
    # The nearest point of the central square, (48 - sigma, 48 - sigma) in the tl crop,
    # still leaves it: 39.542 * 1.47883 = 58.476, i.e. 10.476 px = 1.24 sigma from centre.
    corner = transform_points(centre - SIGMA96, boxes[0], 96, 96)
    np.testing.assert_allclose(corner, [58.476, 58.476], atol=1e-3)
    assert not central_mask(corner[None], 96, 96, SIGMA96)[0]


def test_crop_maps_pixels_and_gaze_the_same_way():
    # A white 2x2 block on pixels 47..48 (centre at (48, 48)) in a black frame, gaze on it.
    frame = np.zeros((1, 96, 96, 3), np.uint8)
    frame[0, 47:49, 47:49] = 255
    for box in corner_boxes(96, 96, SIGMA96):
        crop = crop_resize(frame, box)[0, ..., 0].astype(float)
        rows, cols = np.indices(crop.shape) + 0.5
        centroid = np.array([(crop * cols).sum(), (crop * rows).sum()]) / crop.sum()
        np.testing.assert_allclose(centroid, transform_points([48.0, 48.0], box, 96, 96), atol=0.15)
    aug = central_bias_crops(frame, np.array([[48.0, 48.0]]), np.array([True]), SIGMA96)
    maps = gaussian_maps(aug["aug_gaze"], 96, 96, SIGMA96)
    for crop, m in zip(aug["aug_frames"], maps, strict=True):
        # The map's peak sits on the white block (a brightest pixel) in every crop.
        peak = np.unravel_index(m.argmax(), m.shape)
        assert crop[peak][0] == crop[..., 0].max() == 255


def test_episode_maps_adds_four_crops_per_central_frame_only():
    frames = np.full((3, 96, 96, 3), 100, np.uint8)
    gaze = np.array([[48.0, 50.0], [10.0, 10.0], [48.0, 48.0]], np.float32)
    valid = np.array([True, True, False])
    out = episode_maps(frames, gaze, valid, SaliencyConfig(), hud_rows=12)
    np.testing.assert_array_equal(out["aug_source"], [0, 0, 0, 0])
    np.testing.assert_array_equal(out["aug_corner"], [0, 1, 2, 3])
    assert out["maps"].shape == (3, 96, 96) and not out["maps"][2].any()
    assert np.isnan(out["gaze"][2]).all() and out["aug_maps"].shape == (4, 96, 96)
    # Crops are cut from HUD-masked frames: the bottom crops show black where the HUD was.
    assert out["aug_frames"][2, -1].max() == 0 and out["aug_frames"][0, -1].min() == 100
    none = episode_maps(frames, gaze, valid, SaliencyConfig(debias=False), hud_rows=12)
    assert none["aug_frames"].shape == (0, 96, 96, 3) and none["aug_maps"].shape == (0, 96, 96)


def test_salmaps_reader_errors_name_the_folder(tmp_path):
    with pytest.raises(GazedriveError, match=r"no saliency maps found .*run `gazedrive salmaps`"):
        SalmapsReader(tmp_path)
    (tmp_path / "salmaps" / "def456").mkdir(parents=True)
    (tmp_path / "salmaps" / "def456" / "config.json").write_text("{}")
    with pytest.raises(GazedriveError, match="no salmaps folder matches 'abc'"):
        SalmapsReader(tmp_path, "abc")


def test_damaged_salmaps_stop_training_with_one_line_naming_the_file(
    tiny_dataset, tmp_path, capsys
):
    """Maps written by the salmaps stage, their compressed bytes damaged: numpy raises
    zlib.error as it reads them, which reaches training as the reader's one-line error."""
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    assert main(["gaze", "synth", str(root), "--no-progress"]) == 0
    assert main(["sync", str(root), "--no-progress"]) == 0
    assert main(["salmaps", str(root), "--no-progress"]) == 0
    maps = SalmapsReader(root)
    path = maps.folder / "ep_000000.npz"
    with zipfile.ZipFile(path) as z:
        member = z.getinfo("maps.npy")
    assert member.compress_type == zipfile.ZIP_DEFLATED
    raw = bytearray(path.read_bytes())
    start = member.header_offset + 30 + len(member.filename) + len(member.extra) + 64
    raw[start : start + 100] = os.urandom(100)
    path.write_bytes(bytes(raw))
    with pytest.raises(GazedriveError, match="corrupt saliency file") as info:
        maps.load(0)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)
    capsys.readouterr()
    out = tmp_path / "run"
    argv = ["train", "roadsal", "--data", str(root), "--out", str(out), "--epochs", "1"]
    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: corrupt saliency file" in err and err.count("\n") == 1, err
    assert not out.exists()  # refused before the run folder was made
