"""The dataset format round trip and every bad input the loader must reject (file and field named)."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from pycocotools.coco import COCO

from tomatovision.data import DatasetError, load
from tomatovision.instances import mask_bbox


# --- round trip -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("depth_scale", [1e-3, 1e-4])
def test_round_trip_masks_boxes_depth_labels(tiny_dataset, depth_scale):
    tiny = tiny_dataset(depth_scale=depth_scale)
    ds = load(tiny.root)
    assert len(ds) == 2 and ds.has_depth and ds.skipped == []
    for got, want in zip(ds, tiny.samples):
        assert got.split == want.split
        assert np.array_equal(got.frame.rgb, want.frame.rgb)
        err = np.abs(got.frame.depth.astype(np.float64) - want.frame.depth)
        assert err.max() <= depth_scale / 2 * (1 + 1e-5)
        assert np.array_equal(got.frame.valid, want.frame.valid)
        assert got.frame.intrinsics == want.frame.intrinsics
        assert len(got.instances) == len(want.instances)
        for g, w in zip(got.instances, want.instances):
            assert (g.class_name, g.fruit_id, g.attributes) == (w.class_name, w.fruit_id, w.attributes)
            assert np.array_equal(g.mask, w.mask)
            assert g.bbox == pytest.approx(w.bbox) and g.bbox == pytest.approx(mask_bbox(w.mask))
        assert [f.fruit_id for f in got.fruits] == [f.fruit_id for f in want.fruits]
        for g, w in zip(got.fruits, want.fruits):
            gd, wd = g.to_dict(), w.to_dict()
            assert gd.keys() == wd.keys()
            for k, v in wd.items():
                assert gd[k] == (v if isinstance(v, str) else pytest.approx(v, abs=1e-6)), k


def test_peduncles_link_to_their_fruit(tiny_dataset):
    ds = load(tiny_dataset().root)
    s = ds[0]
    ped = s.instances.of_class("peduncle")
    assert [p.fruit_id for p in ped] == [1]
    assert s.instances.by_fruit(1) is not None and s.fruit(1).category == "I"
    assert [(i, f.fruit_id) for i, f in ds.fruit_labels()] == [(1, 1), (1, 2), (2, 3)]


def test_pycocotools_reads_our_annotations_unchanged(tiny_dataset):
    tiny = tiny_dataset()
    raw = tiny.annotations.read_bytes()
    coco = COCO(str(tiny.annotations))
    assert tiny.annotations.read_bytes() == raw
    ds = load(tiny.root)
    n = 0
    for s in ds:
        for inst in s.instances:
            ann = coco.anns[inst.id]
            assert ann["image_id"] == s.image_id
            assert coco.cats[ann["category_id"]]["name"] == inst.class_name
            assert np.array_equal(coco.annToMask(ann).astype(bool), inst.mask)
            n += 1
    assert n == len(coco.anns) == 6


def test_split_selects_images_and_rejects_unknown(tiny_dataset):
    ds = load(tiny_dataset().root)
    assert [r["id"] for r in ds.split("val").images] == [2]
    with pytest.raises(DatasetError) as e:
        ds.split("test")
    assert e.value.field == "images[].split" and "annotations.json" in e.value.file


# --- bad inputs: each must raise DatasetError naming the file and the field ---------------------------------

def _doc_edit(fn):
    def apply(tiny):
        doc = tiny.doc()
        fn(doc)
        tiny.write_doc(doc)
    return apply


def _ann(doc, ann_id):
    return next(a for a in doc["annotations"] if a["id"] == ann_id)


def _truncate(rel):
    def apply(tiny):
        p = tiny.root / rel
        b = p.read_bytes()
        p.write_bytes(b[: len(b) // 2])
    return apply


def _write_png(rel, arr):
    def apply(tiny):
        assert cv2.imwrite(str(tiny.root / rel), arr)
    return apply


def _set_intr(key, value):
    return _doc_edit(lambda d: d["images"][0]["intrinsics"].__setitem__(key, value))


def _delete_cat_id(doc):
    doc["categories"] = [c for c in doc["categories"] if c["name"] != "main_stem"]


def _dup_fruit(doc):
    a = _ann(doc, 2)
    a["fruit_id"] = a["fruit_3d"]["fruit_id"] = 1


def _poly_outside(doc):
    a = _ann(doc, 1)
    a["segmentation"] = [[10.0, 10.0, 120.0, 10.0, 120.0, 30.0, 10.0, 30.0]]


def _dangling(doc):
    _ann(doc, 3)["fruit_id"] = 99  # annotation 3 is image 1's peduncle


BAD_INPUTS = {
    # name: (mutation, file suffix named, field named (substring))
    "missing rgb": (lambda t: (t.root / "rgb/000001.png").unlink(), "rgb/000001.png", "file_name"),
    "truncated rgb": (_truncate("rgb/000002.png"), "rgb/000002.png", "file_name"),
    "depth uint8": (_write_png("depth/000001.png", np.full((72, 96), 50, np.uint8)), "depth/000001.png", "depth_file"),
    "depth rgb uint16": (_write_png("depth/000001.png", np.full((72, 96, 3), 500, np.uint16)), "depth/000001.png",
                         "depth_file"),
    "depth wrong shape": (_write_png("depth/000002.png", np.full((48, 64), 500, np.uint16)), "depth/000002.png",
                          "depth_file"),
    "truncated depth": (_truncate("depth/000001.png"), "depth/000001.png", "depth_file"),
    "intrinsics missing": (_doc_edit(lambda d: d["images"][0].pop("intrinsics")), "annotations.json",
                           "images[0].intrinsics"),
    "intrinsics fx missing": (_doc_edit(lambda d: d["images"][0]["intrinsics"].pop("fx")), "annotations.json",
                              "images[0].intrinsics.fx"),
    "intrinsics fx NaN": (_set_intr("fx", float("nan")), "annotations.json", "images[0].intrinsics.fx"),
    "intrinsics cy inf": (_set_intr("cy", float("inf")), "annotations.json", "images[0].intrinsics.cy"),
    "intrinsics fx string": (_set_intr("fx", "100"), "annotations.json", "images[0].intrinsics.fx"),
    "intrinsics fx zero": (_set_intr("fx", 0), "annotations.json", "images[0].intrinsics.fx"),
    "intrinsics fx negative": (_set_intr("fx", -1.0), "annotations.json", "images[0].intrinsics.fx"),
    "intrinsics fy negative": (_set_intr("fy", -100.0), "annotations.json", "images[0].intrinsics.fy"),
    "intrinsics depth_scale zero": (_set_intr("depth_scale", 0.0), "annotations.json",
                                    "images[0].intrinsics.depth_scale"),
    "intrinsics size mismatch": (_set_intr("width", 64), "annotations.json", "images[0].intrinsics.width"),
    "image record missing width": (_doc_edit(lambda d: d["images"][1].pop("width")), "annotations.json",
                                   "images[1].width"),
    "rle size not the image's": (_doc_edit(lambda d: _ann(d, 1)["segmentation"].__setitem__("size", [48, 64])),
                                 "annotations.json", "annotations[0](id=1).segmentation.size"),
    "segmentation missing": (_doc_edit(lambda d: _ann(d, 2).pop("segmentation")), "annotations.json",
                             "annotations[1](id=2).segmentation"),
    "bbox outside the image": (_doc_edit(lambda d: _ann(d, 1).__setitem__("bbox", [80.0, 10.0, 30.0, 20.0])),
                               "annotations.json", "annotations[0](id=1).bbox"),
    "bbox negative size": (_doc_edit(lambda d: _ann(d, 1).__setitem__("bbox", [10.0, 10.0, -3.0, 20.0])),
                           "annotations.json", "annotations[0](id=1).bbox"),
    "bbox not 4 numbers": (_doc_edit(lambda d: _ann(d, 1).__setitem__("bbox", [10.0, 10.0])),
                           "annotations.json", "annotations[0](id=1).bbox"),
    "polygon outside the image": (_doc_edit(_poly_outside), "annotations.json", "annotations[0](id=1).segmentation"),
    "unknown category name": (_doc_edit(lambda d: d["categories"].append({"id": 9, "name": "weed"})),
                              "annotations.json", "categories[5].name"),
    "unknown category_id": (_doc_edit(lambda d: _ann(d, 1).__setitem__("category_id", 42)), "annotations.json",
                            "annotations[0](id=1).category_id"),
    "category of an annotation not declared": (_doc_edit(_delete_cat_id), "annotations.json",
                                               "annotations[5](id=6).category_id"),
    "annotation of an unknown image": (_doc_edit(lambda d: _ann(d, 2).__setitem__("image_id", 7)),
                                       "annotations.json", "annotations[1](id=2).image_id"),
    "dangling peduncle fruit_id": (_doc_edit(_dangling), "annotations.json", "(id=3).fruit_id"),
    "duplicate image id": (_doc_edit(lambda d: d["images"][1].__setitem__("id", 1)), "annotations.json",
                           "images[1].id"),
    "duplicate annotation id": (_doc_edit(lambda d: _ann(d, 2).__setitem__("id", 1)), "annotations.json",
                                "annotations[1](id=1).id"),
    "duplicate fruit_id": (_doc_edit(_dup_fruit), "annotations.json", "annotations[1](id=2).fruit_id"),
    "invalid fruit_3d": (_doc_edit(lambda d: _ann(d, 1)["fruit_3d"].__setitem__("approach", "up")),
                         "annotations.json", "annotations[0](id=1).fruit_3d"),
    "invalid json": (lambda t: t.annotations.write_text('{"images": [1, 2,'), "annotations.json", "<json>"),
    "images not a list": (_doc_edit(lambda d: d.__setitem__("images", {})), "annotations.json", "images"),
    "annotations.json missing": (lambda t: t.annotations.unlink(), "annotations.json", "<file>"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_file_and_field(tiny_dataset, case):
    mutate, file_suffix, field = BAD_INPUTS[case]
    tiny = tiny_dataset()
    mutate(tiny)
    _assert_rejected_at_load(tiny, case, file_suffix, field)


def _assert_rejected_at_load(tiny, case, file_suffix, field):
    with pytest.raises(DatasetError) as e:
        load(tiny.root)  # validation happens here, not when a sample is first read
    assert e.value.file.endswith(file_suffix), (case, str(e.value))
    assert field in e.value.field, (case, str(e.value))
    assert file_suffix in str(e.value) and field in str(e.value)


def _jpeg_rgb(truncate=False, exif_orientation=None):
    """Replace image 1's RGB by a JPEG, cut short or carrying an EXIF orientation tag."""
    def apply(tiny):
        from PIL import Image

        im = Image.open(tiny.root / "rgb/000001.png")
        dst = tiny.root / "rgb/000001.jpg"
        exif = Image.Exif()
        if exif_orientation:
            exif[0x0112] = exif_orientation
        im.save(dst, exif=exif.tobytes())
        if truncate:
            dst.write_bytes(dst.read_bytes()[:-200])
        _doc_edit(lambda d: d["images"][0].__setitem__("file_name", "rgb/000001.jpg"))(tiny)
    return apply


def _rgb_only_intr(key, value):
    def edit(doc):
        rec = doc["images"][0]
        rec.pop("depth_file")
        rec["intrinsics"][key] = value
    return _doc_edit(edit)


def _fruit3d(key, value):
    return _doc_edit(lambda d: _ann(d, 1)["fruit_3d"].__setitem__(key, value))


# Inputs the loader must also reject; each of these crashed (TypeError / ValueError at first use) or loaded
# silently wrong data when this test was written.
MORE_BAD_INPUTS = {
    "truncated jpeg rgb": (_jpeg_rgb(truncate=True), "rgb/000001.jpg", "file_name"),
    "rgb-only intrinsics fx zero": (_rgb_only_intr("fx", 0), "annotations.json", "images[0].intrinsics.fx"),
    "rgb-only intrinsics fy NaN": (_rgb_only_intr("fy", float("nan")), "annotations.json",
                                   "images[0].intrinsics.fy"),
    "file_name not a string": (_doc_edit(lambda d: d["images"][0].__setitem__("file_name", 5)), "annotations.json",
                               "images[0].file_name"),
    "depth_file not a string": (_doc_edit(lambda d: d["images"][0].__setitem__("depth_file", None)),
                                "annotations.json", "images[0].depth_file"),
    "info not an object": (_doc_edit(lambda d: d.__setitem__("info", [])), "annotations.json", "info"),
    "category_id a list": (_doc_edit(lambda d: _ann(d, 1).__setitem__("category_id", [1])), "annotations.json",
                           "annotations[0](id=1).category_id"),
    "image_id a list": (_doc_edit(lambda d: _ann(d, 1).__setitem__("image_id", [1])), "annotations.json",
                        "annotations[0](id=1).image_id"),
    "fruit_id a list": (_doc_edit(lambda d: _ann(d, 2).__setitem__("fruit_id", [2])), "annotations.json",
                        "annotations[1](id=2).fruit_id"),
    "polygon not nested": (_doc_edit(lambda d: _ann(d, 1).__setitem__("segmentation", [10, 10, 20, 10, 20, 20])),
                           "annotations.json", "annotations[0](id=1).segmentation"),
    "polygon of strings": (_doc_edit(lambda d: _ann(d, 1).__setitem__("segmentation", [["a"] * 6])),
                           "annotations.json", "annotations[0](id=1).segmentation"),
    "rle counts string malformed": (_doc_edit(lambda d: _ann(d, 1)["segmentation"].__setitem__("counts", "abc")),
                                    "annotations.json", "annotations[0](id=1).segmentation.counts"),
    "rle counts list not summing to h*w": (
        _doc_edit(lambda d: _ann(d, 1)["segmentation"].__setitem__("counts", [5, 10, 3])),
        "annotations.json", "annotations[0](id=1).segmentation.counts"),
    "fruit_3d center NaN": (_fruit3d("center", [float("nan"), 0.0, 0.35]), "annotations.json",
                            "annotations[0](id=1).fruit_3d"),
    "fruit_3d center of 2 numbers": (_fruit3d("center", [0.0, 0.35]), "annotations.json",
                                     "annotations[0](id=1).fruit_3d"),
    "fruit_3d distance inf": (_fruit3d("distance_m", float("inf")), "annotations.json",
                              "annotations[0](id=1).fruit_3d"),
    "fruit_3d fruit_id differs from the annotation's": (_fruit3d("fruit_id", 7), "annotations.json",
                                                         "annotations[0](id=1).fruit_3d"),
    "score NaN": (_doc_edit(lambda d: _ann(d, 1).__setitem__("score", float("nan"))), "annotations.json",
                  "annotations[0](id=1).score"),
}


@pytest.mark.parametrize("case", list(MORE_BAD_INPUTS))
def test_more_bad_inputs_are_rejected_at_load(tiny_dataset, case):
    mutate, file_suffix, field = MORE_BAD_INPUTS[case]
    tiny = tiny_dataset()
    mutate(tiny)
    _assert_rejected_at_load(tiny, case, file_suffix, field)


def test_load_accepts_the_json_path(tiny_dataset):
    tiny = tiny_dataset()
    assert len(load(tiny.annotations)) == 2


# --- lenient mode ---------------------------------------------------------------------------------------------

def test_lenient_skips_and_reports_bad_image_and_annotation(tiny_dataset):
    tiny = tiny_dataset()
    (tiny.root / "rgb/000002.png").unlink()  # image 2 is bad
    doc = tiny.doc()
    _ann(doc, 2)["bbox"] = [90.0, 60.0, 40.0, 40.0]  # fruit 2 of image 1 is bad (it has no peduncle)
    tiny.write_doc(doc)
    with pytest.raises(DatasetError):
        load(tiny.root)
    ds = load(tiny.root, strict=False)
    assert [r["id"] for r in ds.images] == [1]
    assert len(ds.skipped) == 2
    by_field = {s.field: s for s in ds.skipped}
    assert by_field["file_name"].file.endswith("rgb/000002.png")
    assert by_field["annotations[1](id=2).bbox"].file.endswith("annotations.json")
    s = ds[0]
    assert [(i.class_name, i.fruit_id) for i in s.instances] == [("fruit", 1), ("peduncle", 1)]
    rep = ds.report()
    assert rep.startswith("2 skipped") and "rgb/000002.png" in rep and "(id=2).bbox" in rep


def test_lenient_drops_a_peduncle_whose_fruit_was_skipped(tiny_dataset):
    tiny = tiny_dataset()
    doc = tiny.doc()
    _ann(doc, 1)["category_id"] = 42  # fruit 1 is bad, so its peduncle (annotation 3) dangles
    tiny.write_doc(doc)
    ds = load(tiny.root, strict=False)
    assert sorted(s.field for s in ds.skipped) == ["annotations(id=3).fruit_id", "annotations[0](id=1).category_id"]
    assert [(i.class_name, i.fruit_id) for i in ds[0].instances] == [("fruit", 2)]
    assert ds.report().startswith("2 skipped")


def test_lenient_clean_dataset_reports_nothing(tiny_dataset):
    ds = load(tiny_dataset().root, strict=False)
    assert ds.skipped == [] and ds.report() == "0 skipped"


def test_json_nan_is_what_python_writes(tiny_dataset):
    """Guard the NaN case above: json.dumps writes NaN and json.loads reads it back as a float."""
    assert np.isnan(json.loads(json.dumps({"x": float("nan")}))["x"])


def test_jpeg_with_exif_orientation_loads_as_recorded_or_is_rejected(tiny_dataset):
    """The record's width x height describe the stored pixel grid; cv2 rotates by the EXIF tag by default.

    Either the loader reads the stored grid (IMREAD_IGNORE_ORIENTATION) or it rejects the file; it must not
    crash with a ValueError at first use.
    """
    tiny = tiny_dataset()
    _jpeg_rgb(exif_orientation=6)(tiny)
    try:
        ds = load(tiny.root)
    except DatasetError as e:
        assert e.file.endswith("rgb/000001.jpg") and e.field == "file_name"
        return
    rgb = ds[0].frame.rgb
    assert rgb.shape == (72, 96, 3)
    assert np.abs(rgb.astype(int) - tiny.samples[0].frame.rgb).mean() < 8  # JPEG loss only, not rotated


def test_load_from_a_relative_path(tiny_dataset, monkeypatch):
    ds = tiny_dataset()
    monkeypatch.chdir(ds.root.parent)
    loaded = load(ds.root.name)  # the image paths must not get the folder prefixed twice
    assert loaded[0].frame.rgb.shape[2] == 3


def test_load_takes_a_built_card_by_name(tmp_path, monkeypatch):
    from tomatovision.data.errors import DatasetError
    from tomatovision.synth.generator import generate

    monkeypatch.setenv("TOMATOVISION_CACHE", str(tmp_path))
    with pytest.raises(DatasetError, match="dataset build tomato-synth-ci"):
        load("tomato-synth-ci")  # a card, not built in this cache
    generate(tmp_path / "tomato-synth-ci", 1, seed=3, workers=1, progress=False)
    assert len(load("tomato-synth-ci").images) == 1
    with pytest.raises(DatasetError, match="not found"):
        load("no-such-card-or-folder")


def test_short_reprs(tmp_path):
    from tomatovision.synth.generator import generate

    generate(tmp_path / "d", 2, seed=3, workers=1, progress=False)
    ds = load(tmp_path / "d")
    s = ds[0]
    for obj, start, most in ((ds, "Dataset('d', 2 images", 300), (s, "Sample(image_id=1", 300),
                             (s.frame, "RGBDFrame(id=1, 640x480, camera='d405', depth", 120),
                             (s.instances, "Instances(", 200), (s.instances[0], "Instance('fruit', bbox=(", 120)):
        r = repr(obj)
        assert r.startswith(start) and len(r) <= most and "array" not in r and "counts" not in r, r
