"""Pascal VOC import (1-based corners, difficult, class map, bad files), box-only datasets (COCO and YOLO
detection labels too) and their scoring: box AP from pycocotools, no mask metric."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data import DatasetError, load
from tomatovision.data.importers import import_coco
from tomatovision.data.voc import import_voc
from tomatovision.data.yolo import import_yolo_seg

OBJ = """<object><name>{name}</name><difficult>{d}</difficult><bndbox><xmin>{x0}</xmin><ymin>{y0}</ymin>
<xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object>"""


def _xml(fname, w, h, objs):
    return (f"<annotation><folder>JPEGImages</folder><filename>{fname}</filename><size><width>{w}</width>"
            f"<height>{h}</height><depth>3</depth></size>" + "".join(OBJ.format(**o) for o in objs)
            + "</annotation>")


@pytest.fixture
def voc(tmp_path):
    """Two photos: tomato0 (40 x 30) with a box at VOC corners (1, 1)-(10, 20) and a difficult one; tomato1
    (30 x 40) with one box touching the right edge; the source split lists tomato0 as train, tomato1 as test."""
    root = tmp_path / "voc"
    for d in ("Annotations", "JPEGImages", "ImageSets/Main"):
        (root / d).mkdir(parents=True)
    rng = np.random.default_rng(0)
    for stem, (w, h), objs in (("tomato0", (40, 30), [dict(name="tomato", d=0, x0=1, y0=1, x1=10, y1=20),
                                                      dict(name="tomato", d=1, x0=20, y0=5, x1=30, y1=15)]),
                               ("tomato1", (30, 40), [dict(name="tomato", d=0, x0=21, y0=11, x1=30, y1=40)])):
        assert cv2.imwrite(str(root / "JPEGImages" / f"{stem}.jpg"), rng.integers(0, 255, (h, w, 3), np.uint8))
        (root / "Annotations" / f"{stem}.xml").write_text(_xml(f"{stem}.jpg", w, h, objs))
    (root / "ImageSets/Main/train.txt").write_text("tomato0\n")
    (root / "ImageSets/Main/test.txt").write_text("tomato1\n")
    return root


def test_voc_corners_become_pixel_edges_and_difficult_is_ignored(voc, tmp_path):
    rep = import_voc(voc, tmp_path / "out")
    assert (rep.images, rep.annotations) == (2, 3)
    ds = load(tmp_path / "out")
    assert not ds.has_masks
    s0, s1 = ds[0], ds[1]
    assert (s0.split, s1.split) == ("train", "test")
    a = s0.instances[0]
    assert a.class_name == "fruit" and a.bbox == (0.0, 0.0, 10.0, 20.0)  # VOC (1..10) = pixels 0..9
    assert a.attributes["mask_from"] == "box" and a.mask.sum() == 200
    crowd = [x for x in ds.anns[ds.images[0]["id"]] if x["iscrowd"]]
    assert len(crowd) == 1 and crowd[0]["attributes"]["difficult"] is True
    assert s1.instances[0].bbox == (20.0, 10.0, 10.0, 30.0)
    assert any("difficult" in n for n in rep.notes)


@pytest.mark.parametrize("edit, field, words", [
    (lambda x: x.replace("<xmin>1</xmin>", "<xmin>abc</xmin>", 1), "annotation/object[0]/bndbox/xmin",
     "not a number"),
    (lambda x: x.replace("<xmax>10</xmax>", "<xmax>99</xmax>", 1), "annotation/object[0]/bndbox", "outside"),
    (lambda x: x.replace("<width>40</width>", "<width>41</width>"), "annotation/size", "differs"),
    (lambda x: x.replace("</annotation>", ""), "<xml>", "not valid XML"),
    (lambda x: x.replace("<filename>tomato0.jpg</filename>", "<filename>../x.jpg</filename>"),
     "annotation/filename", "not a file name"),
    (lambda x: x.replace("<difficult>0</difficult>", "<difficult>yes</difficult>", 1),
     "annotation/object[0]/difficult", "0 or 1"),
    (lambda x: x.replace("<xmin>1</xmin>", "<xmin>nan</xmin>", 1), "annotation/object[0]/bndbox/xmin", "finite"),
])
def test_bad_voc_file_names_file_and_element(voc, tmp_path, edit, field, words):
    f = voc / "Annotations" / "tomato0.xml"
    f.write_text(edit(f.read_text()))
    with pytest.raises(DatasetError) as e:
        import_voc(voc, tmp_path / "out")
    assert e.value.field == field and words in str(e.value) and "tomato0.xml" in str(e.value)
    assert not (tmp_path / "out").exists()
    rep = import_voc(voc, tmp_path / "lenient", strict=False)  # lenient: skipped and counted
    assert rep.images == 1 and len(rep.skipped) == 1


def test_voc_cli_imports_with_a_class_map_and_refuses_overwrite(voc, tmp_path):
    r = CliRunner().invoke(main, ["dataset", "import", "voc", str(voc), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "2 images, 3 annotations" in r.output
    r = CliRunner().invoke(main, ["dataset", "import", "voc", str(voc), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "refusing to overwrite" in r.output
    r = CliRunner().invoke(main, ["dataset", "import", "voc", str(voc), "--out", str(tmp_path / "p"),
                                  "--map", "tomato=none"])
    assert r.exit_code == 0 and "0 annotations" in r.output and "dropped" in r.output
    r = CliRunner().invoke(main, ["dataset", "import", "voc", str(tmp_path / "nowhere"), "--out", str(tmp_path / "q")])
    assert r.exit_code == 1 and "Annotations" in r.output and "Traceback" not in r.output


def test_box_only_needs_the_declaration(voc, tmp_path):
    import_voc(voc, tmp_path / "out")
    doc = json.loads((tmp_path / "out/annotations.json").read_text())
    del doc["info"]["masks"]
    (tmp_path / "out/annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="info.masks false"):
        load(tmp_path / "out")
    doc["info"]["masks"] = "no"
    (tmp_path / "out/annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="true or false"):
        load(tmp_path / "out")


def test_coco_box_set_imports_box_only(tmp_path):
    (tmp_path / "img").mkdir()
    assert cv2.imwrite(str(tmp_path / "img/a.jpg"), np.zeros((20, 30, 3), np.uint8))
    src = {"images": [{"id": 1, "file_name": "a.jpg", "width": 30, "height": 20}],
           "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [2, 3, 10, 5]}],
           "categories": [{"id": 1, "name": "tomato"}]}
    (tmp_path / "a.json").write_text(json.dumps(src))
    rep = import_coco(tmp_path / "a.json", tmp_path / "img", tmp_path / "out")
    ds = load(tmp_path / "out")
    assert not ds.has_masks and ds[0].instances[0].bbox == (2.0, 3.0, 10.0, 5.0) and "box-only" in str(rep)
    src["annotations"][0]["bbox"] = [2, 3, 40, 5]
    (tmp_path / "a.json").write_text(json.dumps(src))
    with pytest.raises(DatasetError, match="outside"):
        import_coco(tmp_path / "a.json", tmp_path / "img", tmp_path / "out2")


def test_yolo_detection_labels_import_box_only(tmp_path):
    root = tmp_path / "y"
    (root / "images/val").mkdir(parents=True)
    (root / "labels/val").mkdir(parents=True)
    (root / "data.yaml").write_text("names: [tomato]\n")
    assert cv2.imwrite(str(root / "images/val/a.jpg"), np.zeros((20, 40, 3), np.uint8))
    (root / "labels/val/a.txt").write_text("0 0.5 0.5 0.25 0.5\n")
    import_yolo_seg(root, tmp_path / "out")
    ds = load(tmp_path / "out")
    assert not ds.has_masks and ds[0].instances[0].bbox == (15.0, 5.0, 10.0, 10.0) and ds[0].split == "val"
    (root / "labels/val/a.txt").write_text("0 0.5 0.5 0.25 0.5\n0 0.1 0.1 0.3 0.1 0.3 0.3\n")
    with pytest.raises(DatasetError, match="mixes boxes"):
        import_yolo_seg(root, tmp_path / "out2")


class _BoxModel:
    """Predicts fixed boxes (``fruit``): the tiny VOC set's two true boxes and one false one."""

    name, classes, score_threshold = "fixed-boxes", ("fruit",), 0.5

    def describe(self):
        return {"name": self.name}

    def predict(self, frame):
        from tomatovision.models.faster_rcnn import detections_to_instances

        h, w = frame.rgb.shape[:2]
        boxes = [[0, 0, 10, 20], [5, 5, 8, 8]] if w == 40 else [[20, 10, 30, 40]]
        return detections_to_instances(np.array(boxes, float), np.array([0.9, 0.6][:len(boxes)]), (h, w))


def test_box_only_scoring_matches_pycocotools_and_skips_masks(voc, tmp_path):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    from tomatovision.evaluation.coco import evaluate_model

    import_voc(voc, tmp_path / "out")
    m = evaluate_model(_BoxModel(), tmp_path / "out", split=None, task="segmentation", progress=False)
    assert m["segm"]["AP50"] is None and "boxes only" in m["segm"]["not_scored"]
    assert m["operating_point"]["iou_type"] == "bbox"
    op = m["operating_point"]["all"]
    assert (op["tp"], op["fp"], op["fn"]) == (2, 1, 0)
    # the same with pycocotools on the plain COCO dict
    doc = json.loads((tmp_path / "out/annotations.json").read_text())
    gt = COCO()
    gt.dataset = doc
    gt.createIndex()
    dets = [{"image_id": 1, "category_id": 1, "bbox": [0, 0, 10, 20], "score": 0.9},
            {"image_id": 1, "category_id": 1, "bbox": [5, 5, 3, 3], "score": 0.6},
            {"image_id": 2, "category_id": 1, "bbox": [20, 10, 10, 30], "score": 0.9}]
    ev = COCOeval(gt, gt.loadRes(dets), "bbox")
    ev.params.catIds = [1]
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert m["bbox"]["AP50"] == pytest.approx(ev.stats[1], abs=1e-6)
    assert m["bbox"]["AP"] == pytest.approx(ev.stats[0], abs=1e-6)
