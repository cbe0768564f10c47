"""dataset_info / format_info, show_frame, and the ``dataset info`` / ``dataset show`` commands."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data import load
from tomatovision.data.draw import BLOCKED_COLOUR, depth_colour, show_frame
from tomatovision.data.summary import dataset_info, distance_histogram, format_info, quartiles
from tomatovision.data.yolo import export_yolo_seg, import_yolo_seg

VIS3 = 319 / 364  # fruit 3: the stem hides 45 of its 364 silhouette pixels (see tests/conftest.py)


def test_dataset_info_counts(tiny_dataset):
    info = dataset_info(load(tiny_dataset().root))
    assert info["images"] == 2 and info["has_depth"] and info["skipped"] == 0
    assert info["images_by_split"] == {"train": 1, "val": 1}
    assert info["instances_by_class"] == {"fruit": 3, "peduncle": 2, "main_stem": 1}
    assert info["instances_by_split"] == {"train": {"fruit": 2, "peduncle": 1},
                                          "val": {"fruit": 1, "peduncle": 1, "main_stem": 1}}
    assert info["linked_to_fruit"] == {"peduncle": 2}
    assert info["fruits"] == 3 and info["fruits_with_3d"] == 3
    assert info["by_category"] == {"I": 1, "II": 1, "III": 1}
    assert info["by_approach"] == {"left": 1, "front": 1, "right": 0, "blocked": 1}
    assert info["fruit_types"] == {"round": 3}
    assert info["ripeness"] == {"red": 1, "green": 1, "turning": 1}
    # distances 0.359, 0.426, 0.300 m
    assert info["distance_histogram"] == [{"lo_m": 0.3, "hi_m": 0.4, "count": 2},
                                          {"lo_m": 0.4, "hi_m": 0.5, "count": 1}]
    vf = info["visible_fraction"]
    assert vf["n"] == 3 and vf["min"] == pytest.approx(VIS3, abs=1e-4)
    assert vf["q1"] == pytest.approx((VIS3 + 1) / 2, abs=1e-4) and vf["median"] == vf["max"] == 1.0
    json.dumps(info)  # serialisable as is


def test_dataset_info_of_one_split(tiny_dataset):
    info = dataset_info(load(tiny_dataset().root).split("val"))
    assert info["images"] == 1 and info["instances_by_class"] == {"fruit": 1, "peduncle": 1, "main_stem": 1}
    assert info["by_approach"] == {"left": 0, "front": 0, "right": 0, "blocked": 1}
    assert info["visible_fraction"]["median"] == pytest.approx(VIS3, abs=1e-4)


def test_dataset_info_rgb_only_has_no_3d_stats(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("TOMATOVISION_ALLOW_OUTSIDE", "1")  # the export links its images to the source
    tiny = tiny_dataset()
    export_yolo_seg(load(tiny.root), tmp_path / "y")
    info = dataset_info(load(import_yolo_seg(tmp_path / "y", tmp_path / "b").path))
    assert not info["has_depth"] and info["fruits"] == 3 and info["fruits_with_3d"] == 0
    assert info["by_category"] == {} and info["distance_histogram"] == [] and info["visible_fraction"] is None
    assert info["ripeness"] == {"unknown": 3}
    assert "with 3D labels: 0" in format_info(info)


def test_histogram_and_quartiles_edges():
    assert distance_histogram([0.1, 0.35, 0.65]) == [
        {"lo_m": 0.1, "hi_m": 0.2, "count": 1}, {"lo_m": 0.2, "hi_m": 0.3, "count": 0},
        {"lo_m": 0.3, "hi_m": 0.4, "count": 1}, {"lo_m": 0.4, "hi_m": 0.5, "count": 0},
        {"lo_m": 0.5, "hi_m": 0.6, "count": 0}, {"lo_m": 0.6, "hi_m": 0.7, "count": 1}]
    assert distance_histogram([]) == [] and quartiles([]) is None
    q = quartiles([0.0, 1.0, 2.0, 3.0, 4.0])
    assert (q["min"], q["q1"], q["median"], q["q3"], q["max"]) == (0.0, 1.0, 2.0, 3.0, 4.0)


def test_format_info_table(tiny_dataset):
    text = format_info(dataset_info(load(tiny_dataset().root)))
    lines = text.splitlines()
    assert lines[0].startswith("images: 2")
    row = next(ln for ln in lines if ln.startswith("val"))
    assert row.split() == ["val", "1", "1", "1", "1"]
    assert next(ln for ln in lines if ln.startswith("total")).split() == ["total", "2", "3", "2", "1"]
    assert "approach          left: 1  front: 1  right: 0  blocked: 1" in text
    assert any(ln.strip().startswith("0.3-0.4      2") for ln in lines)
    assert "median 1.00" in text


# --- show_frame ------------------------------------------------------------------------------------------------

def test_show_frame_layout_and_marks(tiny_dataset):
    tiny = tiny_dataset()
    ds = load(tiny.root)
    s0, s1 = ds[0], ds[1]
    img = show_frame(s0)
    assert img.shape == (72, 192, 3) and img.dtype == np.uint8
    left, right = img[:, :96], img[:, 96:]
    # depth panel: the top-left hole is black, every valid pixel is coloured
    assert not right[:8, :8].any()
    assert (right[8:].reshape(-1, 3).max(1) > 0).all()
    intr = s0.frame.intrinsics
    # fruit 1 (front): the projected centre is a white dot
    u, v = np.rint(intr.project(np.array(s0.fruit(1).center))).astype(int)
    assert tuple(left[v, u]) == (255, 255, 255)
    # fruit 2 (left): a white arrow on the fruit's left, on the centre row, none on its right
    c2 = np.array(s0.fruit(2).center)
    u, v = np.rint(intr.project(c2)).astype(int)
    r = intr.fx * 0.04 / c2[2]
    row = left[v]
    white = np.where(row.min(1) > 180)[0]  # anti-aliased white
    assert ((white < u - r) & (white > u - 3 * r)).sum() >= 5
    assert not ((white > u + r + 1)).any()
    # masks are tinted: fruit pixels away from the marks are pulled toward the fruit colour
    m = s0.instances.by_fruit(1).mask.copy()
    m[:, 20:30] = False
    raw = s0.frame.rgb[m].astype(int)
    assert np.abs(left[m].astype(int) - raw).mean() > 5
    # fruit 3 (blocked): a red X through the centre
    img1 = show_frame(s1)
    u, v = np.rint(s1.frame.intrinsics.project(np.array(s1.fruit(3).center))).astype(int)
    assert tuple(img1[v, u]) == BLOCKED_COLOUR


def test_show_frame_rgb_only_sample(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("TOMATOVISION_ALLOW_OUTSIDE", "1")  # the export links its images to the source
    export_yolo_seg(load(tiny_dataset().root), tmp_path / "y")
    s = load(import_yolo_seg(tmp_path / "y", tmp_path / "b").path)[1]
    img = show_frame(s)
    assert img.shape == (72, 192, 3) and not img[:, 96:].any()


def test_depth_colour_near_is_red_far_is_blue():
    d = np.array([[0.0, 0.3, 0.9, np.nan]], np.float32)
    c = depth_colour(d, (0.3, 0.9)).astype(int)
    assert c[0, 0].tolist() == [0, 0, 0] and c[0, 3].tolist() == [0, 0, 0]
    assert c[0, 1, 0] > c[0, 1, 2] and c[0, 2, 2] > c[0, 2, 0]


# --- CLI ------------------------------------------------------------------------------------------------------

def test_cli_info_text_json_and_split(tiny_dataset):
    root = str(tiny_dataset().root)
    r = CliRunner()
    res = r.invoke(main, ["dataset", "info", root])
    assert res.exit_code == 0, res.output
    assert "images: 2" in res.output and "peduncle category I: 1  II: 1  III: 1" in res.output
    res = r.invoke(main, ["dataset", "info", root, "--json", "--split", "train"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["images"] == 1 and info["instances_by_class"] == {"fruit": 2, "peduncle": 1}
    res = r.invoke(main, ["dataset", "info", root, "--split", "test"])
    assert res.exit_code == 1 and "no image in split 'test'" in res.output


def test_cli_info_errors_name_the_file(tiny_dataset, tmp_path):
    tiny = tiny_dataset()
    tiny.annotations.write_text("{")
    res = CliRunner().invoke(main, ["dataset", "info", str(tiny.root)])
    assert res.exit_code == 1 and "annotations.json: <json>" in res.output
    res = CliRunner().invoke(main, ["dataset", "info", "no-such-card"])
    assert res.exit_code == 1 and "no dataset card named 'no-such-card'" in res.output


def test_cli_show_writes_png(tiny_dataset, tmp_path):
    root = str(tiny_dataset().root)
    out = tmp_path / "shots" / "f1.png"
    res = CliRunner().invoke(main, ["dataset", "show", root, "--frame", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "image id 2" in res.output
    img = cv2.imread(str(out))
    assert img.shape == (72, 192, 3)
    res = CliRunner().invoke(main, ["dataset", "show", root, "--frame", "2", "--out", str(out)])
    assert res.exit_code == 2 and "0..1" in res.output
