"""COCO (Laboro Tomato style) and YOLO-segmentation import, YOLO export, and their CLI commands."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from tomatovision.cli import main
from tomatovision.data import DatasetError, load
from tomatovision.data.importers import import_coco, map_category
from tomatovision.data.yolo import export_yolo_seg, import_yolo_seg, mask_to_polygon, polygon_to_mask

LABORO_CATS = ["b_fully_ripened", "b_half_ripened", "b_green", "l_fully_ripened", "l_half_ripened", "l_green"]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / float((a | b).sum())


def _disc(h, w, cx, cy, r):
    v, u = np.mgrid[:h, :w]
    return (u - cx) ** 2 + (v - cy) ** 2 <= r * r


@pytest.fixture
def laboro(tmp_path):
    """A 2-image Laboro-Tomato-style COCO dataset (jpg images) with polygon, multi-polygon and RLE masks."""
    img_dir = tmp_path / "laboro" / "images"
    img_dir.mkdir(parents=True)
    rng = np.random.default_rng(3)
    sizes = {"IMG_0001.jpg": (60, 80), "IMG_0002.jpg": (48, 64)}  # (h, w)
    for name, (h, w) in sizes.items():
        assert cv2.imwrite(str(img_dir / name), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    rle = mask_utils.encode(np.asfortranarray(_disc(48, 64, 30, 20, 9).astype(np.uint8)))
    # an uncompressed RLE (iscrowd=1): run lengths of the column-major flattened mask
    flat = _disc(48, 64, 50, 35, 6).T.ravel().astype(np.uint8)
    runs, cur, n = [], 0, 0
    for x in flat:
        if x != cur:
            runs.append(n)
            cur, n = x, 0
        n += 1
    runs.append(n)
    doc = {
        "images": [{"id": 10, "file_name": "IMG_0001.jpg", "width": 80, "height": 60},
                   {"id": 11, "file_name": "IMG_0002.jpg", "width": 64, "height": 48}],
        "categories": [{"id": i + 1, "name": n, "supercategory": "tomato"} for i, n in enumerate(LABORO_CATS)],
        "annotations": [
            {"id": 1, "image_id": 10, "category_id": 1, "iscrowd": 0, "bbox": [10, 10, 20, 20], "area": 300,
             "segmentation": [[10.0, 15.0, 20.0, 10.0, 30.0, 15.0, 30.0, 25.0, 20.0, 30.0, 10.0, 25.0]]},
            {"id": 2, "image_id": 10, "category_id": 6, "iscrowd": 0, "bbox": [40, 30, 35, 25], "area": 200,
             "segmentation": [[40.0, 30.0, 50.0, 30.0, 50.0, 40.0, 40.0, 40.0],
                              [60.0, 45.0, 75.0, 45.0, 75.0, 55.0, 60.0, 55.0]]},
            {"id": 3, "image_id": 11, "category_id": 2, "iscrowd": 0, "bbox": [21, 11, 19, 19], "area": 250,
             "segmentation": {"size": [48, 64], "counts": rle["counts"].decode("ascii")}},
            {"id": 4, "image_id": 11, "category_id": 4, "iscrowd": 1, "bbox": [44, 29, 13, 13], "area": 110,
             "segmentation": {"size": [48, 64], "counts": runs}},
        ],
    }
    ann = tmp_path / "laboro" / "annotations" / "train.json"
    ann.parent.mkdir()
    ann.write_text(json.dumps(doc))
    return ann, img_dir, doc


def _edit(path, fn):
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


# --- COCO -----------------------------------------------------------------------------------------------------

def test_import_coco_laboro_masks_classes_attributes(laboro, tmp_path):
    ann, img_dir, _ = laboro
    out = tmp_path / "imported"
    rep = import_coco(ann, img_dir, out, split="train")
    assert (rep.images, rep.annotations, rep.skipped) == (2, 4, [])
    assert sorted(p.name for p in out.iterdir()) == ["annotations.json"]  # images are not copied
    ds = load(out)
    assert not ds.has_depth and ds.image_root == img_dir.resolve()
    assert ds.doc["info"]["image_root"] == str(img_dir.resolve())
    src = COCO(str(ann))
    want_attr = {1: {"ripeness": "fully_ripened", "size": "big"}, 2: {"ripeness": "green", "size": "little"},
                 3: {"ripeness": "half_ripened", "size": "big"}, 4: {"ripeness": "fully_ripened", "size": "little"}}
    seen = 0
    for s in ds:
        assert s.split == "train" and s.frame.rgb.shape == (s.frame.intrinsics.height, s.frame.intrinsics.width, 3)
        assert s.frame.depth.shape == s.frame.rgb.shape[:2] and not s.frame.depth.any()
        for inst in s.instances:
            assert inst.class_name == "fruit" and inst.attributes == want_attr[inst.id]
            ref = src.annToMask(src.anns[inst.id]).astype(bool)
            assert ref.sum() > 20 and np.array_equal(inst.mask, ref)
            x, y, w, h = inst.bbox
            ys, xs = np.nonzero(ref)
            assert (x, y, w, h) == (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
            seen += 1
    assert seen == 4


def test_import_coco_peduncle_and_stem_names_and_category_map(laboro, tmp_path):
    ann, img_dir, _ = laboro

    def add(doc):
        doc["categories"] += [{"id": 7, "name": "Peduncle"}, {"id": 8, "name": "main stem"}, {"id": 9, "name": "weed"}]
        doc["annotations"] += [
            {"id": 5, "image_id": 10, "category_id": 7, "segmentation": [[5.0, 5.0, 8.0, 5.0, 8.0, 12.0, 5.0, 12.0]]},
            {"id": 6, "image_id": 10, "category_id": 8,
             "segmentation": [[70.0, 0.0, 73.0, 0.0, 73.0, 59.0, 70.0, 59.0]]},
            {"id": 7, "image_id": 11, "category_id": 9, "segmentation": [[1.0, 1.0, 9.0, 1.0, 9.0, 9.0]]},
        ]
    _edit(ann, add)
    with pytest.raises(DatasetError) as e:
        import_coco(ann, img_dir, tmp_path / "a")
    assert e.value.file == str(ann) and e.value.field == "categories[8].name" and "weed" in e.value.message
    assert not (tmp_path / "a" / "annotations.json").exists()
    ds = load(import_coco(ann, img_dir, tmp_path / "b", category_map={"weed": None}).path)
    classes = {i.id: i.class_name for s in ds for i in s.instances}
    assert classes == {1: "fruit", 2: "fruit", 3: "fruit", 4: "fruit", 5: "peduncle", 6: "main_stem"}
    ds = load(import_coco(ann, img_dir, tmp_path / "c", category_map={"weed": "leaf"}).path)
    assert {i.id: i.class_name for s in ds for i in s.instances}[7] == "leaf"


def test_map_category_rules():
    assert map_category("b_half_ripened", None, "f", "x") == ("fruit", {"ripeness": "half_ripened", "size": "big"})
    assert map_category("Stem", None, "f", "x") == ("main_stem", {})
    assert map_category("pedicel", None, "f", "x") == ("peduncle", {})
    assert map_category("leaf", {"leaf": {"class": "leaf", "attributes": {"k": 1}}}, "f", "x") == ("leaf", {"k": 1})
    with pytest.raises(ValueError, match="unknown class"):
        map_category("x", {"x": "flower"}, "f", "x")


def test_import_coco_never_overwrites(laboro, tmp_path):
    ann, img_dir, _ = laboro
    out = tmp_path / "user"
    out.mkdir()
    (out / "annotations.json").write_text('{"mine": 1}')
    with pytest.raises(FileExistsError):
        import_coco(ann, img_dir, out)
    assert (out / "annotations.json").read_text() == '{"mine": 1}'
    import_coco(ann, img_dir, out, overwrite=True)
    assert len(load(out)) == 2
    # the source json itself is never replaced, even with overwrite=True
    src = tmp_path / "laboro" / "annotations" / "annotations.json"
    src.write_text(ann.read_text())
    with pytest.raises(FileExistsError, match="source"):
        import_coco(src, img_dir, src.parent, overwrite=True)
    assert json.loads(src.read_text()) == json.loads(ann.read_text())


@pytest.mark.parametrize("case,edit,file_end,field", [
    ("missing image", lambda d: d["images"][1].__setitem__("file_name", "nope.jpg"), "nope.jpg",
     "images[1].file_name"),
    ("wrong size", lambda d: d["images"][0].__setitem__("width", 81), "train.json", "images[0].width/height"),
    ("rle size", lambda d: d["annotations"][2]["segmentation"].__setitem__("size", [40, 64]), "train.json",
     "annotations[2].segmentation.size"),
    ("rle sum", lambda d: d["annotations"][3]["segmentation"]["counts"].append(3), "train.json",
     "annotations[3].segmentation.counts"),
    ("odd polygon", lambda d: d["annotations"][0]["segmentation"][0].pop(), "train.json",
     "annotations[0].segmentation[0]"),
    ("polygon outside", lambda d: d["annotations"][0].__setitem__("segmentation", [[200.0, 200, 220, 200, 220, 220]]),
     "train.json", "annotations[0].segmentation"),
    ("unknown category id", lambda d: d["annotations"][0].__setitem__("category_id", 99), "train.json",
     "annotations[0].category_id"),
    ("unknown image id", lambda d: d["annotations"][0].__setitem__("image_id", 99), "train.json",
     "annotations[0].image_id"),
    ("duplicate annotation id", lambda d: d["annotations"][1].__setitem__("id", 1), "train.json",
     "annotations[1].id"),
    ("duplicate image id", lambda d: d["images"][1].__setitem__("id", 10), "train.json", "images[1].id"),
])
def test_import_coco_bad_input(laboro, tmp_path, case, edit, file_end, field):
    ann, img_dir, _ = laboro
    _edit(ann, edit)
    with pytest.raises(DatasetError) as e:
        import_coco(ann, img_dir, tmp_path / "o")
    assert e.value.file.endswith(file_end) and e.value.field == field, (case, str(e.value))
    assert not (tmp_path / "o" / "annotations.json").exists()


def test_import_coco_invalid_json(laboro, tmp_path):
    ann, img_dir, _ = laboro
    ann.write_text("{oops")
    with pytest.raises(DatasetError) as e:
        import_coco(ann, img_dir, tmp_path / "o")
    assert e.value.field == "<json>" and e.value.file == str(ann)


def test_import_coco_lenient_skips_and_reports(laboro, tmp_path):
    ann, img_dir, _ = laboro
    (img_dir / "IMG_0002.jpg").unlink()
    _edit(ann, lambda d: d["annotations"][1].__setitem__("category_id", 99))
    rep = import_coco(ann, img_dir, tmp_path / "o", strict=False)
    assert (rep.images, rep.annotations) == (1, 1)
    assert sorted(s.field for s in rep.skipped) == ["annotations[1].category_id", "images[1].file_name"]
    assert "2 skipped" in str(rep)
    ds = load(rep.path)
    assert len(ds) == 1 and len(ds.doc["info"]["import_skipped"]) == 2


# --- YOLO -----------------------------------------------------------------------------------------------------

def test_mask_to_polygon_merges_parts_and_pads_dots():
    m = _disc(40, 50, 15, 20, 8) | _disc(40, 50, 38, 20, 6)
    poly = mask_to_polygon(m)
    assert _iou(polygon_to_mask(poly, 40, 50), m) > 0.95
    dot = np.zeros((10, 10), bool)
    dot[4, 6] = True
    p = mask_to_polygon(dot)
    assert len(p) == 3 and np.array_equal(polygon_to_mask(p, 10, 10), dot)
    assert mask_to_polygon(np.zeros((5, 5), bool)) is None


def test_yolo_round_trip_preserves_masks(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("TOMATOVISION_ALLOW_OUTSIDE", "1")  # the export links its images to the source
    tiny = tiny_dataset()
    ds = load(tiny.root)
    rep = export_yolo_seg(ds, tmp_path / "yolo")
    assert rep.images == {"train": 1, "val": 1} and rep.instances == {"fruit": 3, "peduncle": 2, "main_stem": 1}
    data = yaml.safe_load((tmp_path / "yolo" / "data.yaml").read_text())
    assert data["names"] == {0: "fruit", 1: "peduncle", 2: "main_stem"}
    assert (data["train"], data["val"]) == ("images/train", "images/val")
    img = tmp_path / "yolo" / "images" / "train" / "000001.png"
    assert img.is_symlink() and img.resolve() == (tiny.root / "rgb" / "000001.png").resolve()
    lines = (tmp_path / "yolo" / "labels" / "val" / "000002.txt").read_text().splitlines()
    assert [ln.split()[0] for ln in lines] == ["0", "1", "2"]
    assert all(0 <= float(v) <= 1 for ln in lines for v in ln.split()[1:])

    back = load(import_yolo_seg(tmp_path / "yolo", tmp_path / "back").path)
    assert [(r["split"], r["width"], r["height"]) for r in back.images] == [("train", 96, 72), ("val", 96, 72)]
    ious = []
    for got, want in zip(back, tiny.samples):
        assert np.array_equal(got.frame.rgb, want.frame.rgb)
        assert [i.class_name for i in got.instances] == [i.class_name for i in want.instances]
        ious += [_iou(g.mask, w.mask) for g, w in zip(got.instances, want.instances)]
    assert len(ious) == 6 and min(ious) > 0.9
    # the convex masks come back exactly; fruit 3 (split by the stem) loses only the bridge line
    assert sorted(ious)[1] == pytest.approx(1.0)


def test_yolo_export_filters_classes_and_splits_and_copies(tiny_dataset, tmp_path):
    ds = load(tiny_dataset().root)
    rep = export_yolo_seg(ds, tmp_path / "y", classes=("peduncle", "fruit"), splits=["val"], link=False)
    assert rep.images == {"val": 1} and rep.instances == {"peduncle": 1, "fruit": 1}
    img = tmp_path / "y" / "images" / "val" / "000002.png"
    assert img.is_file() and not img.is_symlink()
    assert [ln.split()[0] for ln in (tmp_path / "y/labels/val/000002.txt").read_text().splitlines()] == ["1", "0"]
    with pytest.raises(FileExistsError):
        export_yolo_seg(ds, tmp_path / "y")
    with pytest.raises(ValueError, match="classes"):
        export_yolo_seg(ds, tmp_path / "z", classes=("tomato",))


def _yolo_root(tmp_path, names, lines, split="train"):
    root = tmp_path / "yroot"
    (root / "images" / split).mkdir(parents=True)
    (root / "labels" / split).mkdir(parents=True)
    (root / "data.yaml").write_text(yaml.safe_dump({"names": names}))
    cv2.imwrite(str(root / "images" / split / "a.jpg"), np.zeros((40, 50, 3), np.uint8))
    cv2.imwrite(str(root / "images" / split / "b.png"), np.zeros((40, 50, 3), np.uint8))
    (root / "labels" / split / "a.txt").write_text("\n".join(lines) + "\n")
    return root


def test_import_yolo_names_list_and_background_image(tmp_path):
    root = _yolo_root(tmp_path, ["l_green", "peduncle"], ["0 0.1 0.1 0.5 0.1 0.5 0.5 0.1 0.5", "1 0 0 0.1 0 0.1 0.2"])
    rep = import_yolo_seg(root, tmp_path / "o")
    assert (rep.images, rep.annotations) == (2, 2) and "1 images have no label file" in rep.notes[0]
    ds = load(rep.path)
    s = ds[0]
    assert s.file_name == "images/train/a.jpg" and s.split == "train"
    fruit, ped = s.instances
    assert fruit.class_name == "fruit" and fruit.attributes == {"ripeness": "green", "size": "little"}
    # x 0.1..0.5 of 50 px -> columns 5..25, y 0.1..0.5 of 40 px -> rows 4..20, boundary included
    assert fruit.bbox == (5.0, 4.0, 21.0, 17.0) and fruit.area == 21 * 17
    assert ped.class_name == "peduncle" and len(ds[1].instances) == 0


@pytest.mark.parametrize("line,field,msg", [
    ("0 0.1 0.1 0 0.2", "line 1", "box"),  # a detection box needs w, h > 0 (boxes import: test_voc.py)
    ("0 0.1 0.1 0.2 0.2 0.3", "line 1", "even"),
    ("0 0.1 0.1 1.2 0.2 0.3 0.3", "line 1", "normalised"),
    ("5 0.1 0.1 0.2 0.2 0.3 0.3", "line 1.class", "class index 5"),
    ("zero 0.1 0.1 0.2 0.2 0.3 0.3", "line 1", "numbers"),
])
def test_import_yolo_bad_label_lines(tmp_path, line, field, msg):
    root = _yolo_root(tmp_path, {0: "fruit"}, [line])
    with pytest.raises(DatasetError) as e:
        import_yolo_seg(root, tmp_path / "o")
    assert e.value.file.endswith("labels/train/a.txt") and e.value.field == field and msg in e.value.message
    rep = import_yolo_seg(root, tmp_path / "o", strict=False)
    assert rep.images == 1 and [s.field for s in rep.skipped] == [field]


def test_import_yolo_bad_yaml(tmp_path):
    root = _yolo_root(tmp_path, {0: "fruit"}, [])
    (root / "data.yaml").write_text("path: x\n")
    with pytest.raises(DatasetError) as e:
        import_yolo_seg(root, tmp_path / "o")
    assert e.value.file.endswith("data.yaml") and e.value.field == "names"
    (root / "data.yaml").write_text(yaml.safe_dump({"names": ["fruit", "flower"]}))
    with pytest.raises(DatasetError) as e:
        import_yolo_seg(root, tmp_path / "o")
    assert e.value.field == "names[1]" and "flower" in e.value.message


# --- CLI ------------------------------------------------------------------------------------------------------

def test_cli_import_coco_and_yolo_export_import(laboro, tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("TOMATOVISION_ALLOW_OUTSIDE", "1")  # the export links its images to the source
    ann, img_dir, _ = laboro
    r = CliRunner()
    res = r.invoke(main, ["dataset", "import", "coco", "--json", str(ann), "--images", str(img_dir),
                          "--out", str(tmp_path / "c"), "--split", "train"])
    assert res.exit_code == 0, res.output
    assert "2 images, 4 annotations, 0 skipped" in res.output and len(load(tmp_path / "c")) == 2
    res = r.invoke(main, ["dataset", "import", "coco", "--json", str(ann), "--images", str(img_dir),
                          "--out", str(tmp_path / "c")])
    assert res.exit_code == 1 and "refusing to overwrite" in res.output
    tiny = tiny_dataset()
    res = r.invoke(main, ["dataset", "export", "yolo", str(tiny.root), "--out", str(tmp_path / "y"),
                          "--classes", "fruit,peduncle"])
    assert res.exit_code == 0, res.output
    assert "instances {'fruit': 3, 'peduncle': 2}" in res.output
    res = r.invoke(main, ["dataset", "import", "yolo", str(tmp_path / "y"), "--out", str(tmp_path / "yb")])
    assert res.exit_code == 0, res.output
    assert sum(len(s.instances) for s in load(tmp_path / "yb")) == 5


def test_cli_import_coco_map_and_errors(laboro, tmp_path):
    ann, img_dir, _ = laboro
    _edit(ann, lambda d: d["categories"].append({"id": 9, "name": "weed"}))
    r = CliRunner()
    args = ["dataset", "import", "coco", "--json", str(ann), "--images", str(img_dir), "--out", str(tmp_path / "c")]
    res = r.invoke(main, args)
    assert res.exit_code == 1 and "categories[6].name" in res.output and "train.json" in res.output
    res = r.invoke(main, args + ["--map", "weed=none"])
    assert res.exit_code == 0 and "dropped by category_map" in res.output
    res = r.invoke(main, args + ["--map", "weed", "--overwrite"])
    assert res.exit_code == 2 and "NAME=CLASS" in res.output
