"""Real-photo scoring (evaluation/real.py): AP50 interval over resampled photos, recall at precision, the
stage in a run (config ``[real]``), the report section; the real card's split file and test copy."""
from __future__ import annotations

import json

import pytest

from tomatovision.evaluation.real import ap50_interval, recall_at_precision


def _gt(n=6):
    return {"images": [{"id": i, "width": 50, "height": 50, "file_name": f"{i}.jpg"} for i in range(1, n + 1)],
            "annotations": [{"id": i, "image_id": i, "category_id": 1, "bbox": [10, 10, 20, 20], "area": 400,
                             "iscrowd": 0} for i in range(1, n + 1)],
            "categories": [{"id": 1, "name": "fruit"}]}


def test_ap50_interval_perfect_and_half():
    gt = _gt()
    perfect = [{"image_id": i, "category_id": 1, "bbox": [10, 10, 20, 20], "score": 0.9} for i in range(1, 7)]
    r = ap50_interval(gt, perfect, 1, n_resamples=50)
    assert r["value"] == pytest.approx(1.0) and r["ci95"] == [1.0, 1.0] and r["n_images"] == 6
    half = perfect[:3]  # three photos' fruit found, three missed
    r = ap50_interval(gt, half, 1, n_resamples=200, seed=1)
    assert r["value"] == pytest.approx(0.5, abs=0.02)
    lo, hi = r["ci95"]
    assert lo < 0.5 < hi and hi - lo > 0.3  # 6 photos: a wide interval, not a certainty
    assert ap50_interval(gt, half, 1, n_resamples=200, seed=1) == r  # seeded


def test_recall_at_precision_picks_the_most_recall():
    curve = {"score": [0.9, 0.8, 0.5, 0.2], "precision": [1.0, 0.95, 0.91, 0.6], "recall": [0.2, 0.5, 0.7, 0.9]}
    assert recall_at_precision(curve, 0.9) == {"precision": 0.9, "recall": 0.7, "threshold": 0.5}
    assert recall_at_precision(curve, 0.99)["recall"] == 0.2
    assert recall_at_precision({"score": [0.5], "precision": [0.5], "recall": [0.5]}, 0.9)["recall"] is None


def test_real_stage_in_a_run_and_its_report(tmp_path):
    from tomatovision.config import RunConfig
    from tomatovision.data.voc import import_voc
    from tomatovision.pipeline import run_stage_results
    from tomatovision.report.build import real_section
    import cv2
    import numpy as np

    root = tmp_path / "voc"
    for d in ("Annotations", "JPEGImages"):
        (root / d).mkdir(parents=True)
    for k in range(3):  # a red disc on green: cr-threshold finds it
        img = np.zeros((60, 80, 3), np.uint8)
        img[:] = (40, 140, 40)
        cv2.circle(img, (30 + 5 * k, 30), 12, (30, 30, 220), -1)
        cv2.imwrite(str(root / "JPEGImages" / f"t{k}.jpg"), img)
        (root / "Annotations" / f"t{k}.xml").write_text(
            f"<annotation><filename>t{k}.jpg</filename><size><width>80</width><height>60</height></size>"
            f"<object><name>tomato</name><bndbox><xmin>{19 + 5 * k}</xmin><ymin>19</ymin><xmax>{43 + 5 * k}</xmax>"
            f"<ymax>43</ymax></bndbox></object></annotation>")
    import_voc(root, tmp_path / "real", split="test")
    cfg = RunConfig(data=str(tmp_path / "real"), real={"data": str(tmp_path / "real"), "models": ["cr-threshold"],
                                                       "resamples": 20})
    assert cfg.stages() == ["real"]
    res, errors = run_stage_results(cfg, tmp_path / "out")
    assert not errors
    r = res.real["cr-threshold"]
    x = r.metrics["real"]
    assert x["box_ap50"]["n_images"] == 3 and x["box_ap50"]["value"] == pytest.approx(1.0)
    assert r.metrics["segm"]["not_scored"] and r.metrics["classes"] == ["fruit"]
    assert (tmp_path / "out/real/cr-threshold/metrics.json").is_file()
    doc = res.doc()
    assert doc["real"]["cr-threshold"]["real"]["box_ap50"]["value"] == pytest.approx(1.0)
    sec = real_section(res.real, tmp_path / "out")
    assert sec.rows[0].ours == pytest.approx(1.0) and sec.rows[0].met is True
    json.dumps(doc, default=str, allow_nan=False)


def test_real_card_split_file_keeps_groups_together_and_test_copy_loads():
    from tomatovision.data import load
    from tomatovision.data.cards import read_card
    from tomatovision.data.real_cards import read_split, split_file, test_copy

    card = read_card("tomato-real-v1")
    doc = read_split(split_file(card))
    by_group: dict[int, set] = {}
    for r in doc["images"]:
        by_group.setdefault(r["group"], set()).add(r["split"])
    assert all(len(v) == 1 for v in by_group.values())  # no near-duplicate group spans two splits
    assert doc["summary"]["images"] == 895 and sum(doc["summary"]["splits"].values()) == 895
    copy = load(test_copy(card))
    test = {r["file"] for r in doc["images"] if r["split"] == "test"}
    assert {r["file_name"].split("/")[-1] for r in copy.images} == test
    assert not copy.has_masks and sum(len(copy.anns.get(r["id"], [])) for r in copy.images) > 500


def test_real_card_split_matches_the_shared_photos():
    """The committed split file names the shared photos' bytes (sha256); its phash column is recomputed."""
    from tomatovision.data.cards import read_card
    from tomatovision.data.dedup import phash
    from tomatovision.data.real_cards import read_split, source_folder, split_file
    from tomatovision.paths import file_sha256

    card = read_card("tomato-real-v1")
    src = source_folder(card)
    if not (src / "JPEGImages").is_dir():
        pytest.skip(f"{src} is absent (the card builds from its test copy)")
    doc = read_split(split_file(card))
    for r in doc["images"][::37]:
        f = src / "JPEGImages" / r["file"]
        assert file_sha256(f) == r["sha256"]
        assert bin(phash(f) ^ int(r["phash"], 16)).count("1") <= 2  # a hash, not a byte-exact figure
