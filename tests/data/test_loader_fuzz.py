"""Fuzz the annotations' schema (hypothesis): a structurally valid document with one field replaced by a random
JSON value either loads, and then every value the evaluations read is well-formed, or raises DatasetError naming
the file; it never crashes the loader and never loads silently wrong."""
import copy
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import write_tiny_dataset
from tomatovision.data import DatasetError, load
from tomatovision.instances import decode_mask

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)

IMAGE_FIELDS = ["id", "file_name", "depth_file", "width", "height", "split", "intrinsics", "intrinsics.fx",
                "intrinsics.cx", "intrinsics.depth_scale", "intrinsics.width"]
ANN_FIELDS = ["id", "image_id", "category_id", "bbox", "area", "iscrowd", "fruit_id", "score", "segmentation",
              "segmentation.counts", "segmentation.size", "attributes", "fruit_3d", "fruit_3d.center",
              "fruit_3d.semi_axes", "fruit_3d.growth_axis", "fruit_3d.phi_deg", "fruit_3d.theta_deg",
              "fruit_3d.approach", "fruit_3d.category", "fruit_3d.visible_fraction", "fruit_3d.fruit_id",
              "fruit_3d.clearance_m"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz") / "ds"
    write_tiny_dataset(root)
    return root, json.loads((root / "annotations.json").read_text())


def _put(doc: dict, where: str, k: int, path: str, value) -> None:
    obj = doc[where][k]
    keys = path.split(".")
    for key in keys[:-1]:
        if not isinstance(obj.get(key), dict):
            return
        obj = obj[key]
    obj[keys[-1]] = value


def _well_formed(ds) -> None:
    """What the evaluations rely on, for every image and annotation that loaded."""
    for rec in ds.images:
        assert isinstance(rec["width"], int) and rec["width"] > 0 and isinstance(rec["height"], int)
        s = ds.sample(rec)
        h, w = s.frame.rgb.shape[:2]
        assert (h, w) == (rec["height"], rec["width"])
        for inst in s.instances:
            m = inst.mask
            assert m.shape == (h, w)
            assert all(math.isfinite(b) for b in inst.bbox) and inst.area >= 0
        for f in s.fruits:
            assert all(math.isfinite(x) for x in (*f.center, *f.semi_axes, f.phi_deg, f.theta_deg))
            assert min(f.semi_axes) > 0
    for anns in ds.anns.values():
        for a in anns:
            if "_rle" in a:
                assert decode_mask(a["_rle"]).shape == tuple(a["_rle"]["size"])
            assert isinstance(a["area"], (int, float)) and a["area"] >= 0 and np.isfinite(a["area"])


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])  # examples, seed: the profile (conftest)
@given(where=st.sampled_from(["images", "annotations"]), k=st.integers(0, 5), field=st.data(), value=JSON_VALUES)
def test_one_wrong_field_never_crashes_and_never_loads_wrong(tiny, tmp_path_factory, where, k, field, value):
    root, doc = tiny
    doc = copy.deepcopy(doc)
    k = k % len(doc[where])
    path = field.draw(st.sampled_from(IMAGE_FIELDS if where == "images" else ANN_FIELDS))
    _put(doc, where, k, path, value)
    ann = root / "fuzz.json"  # beside the images: the loader reads <folder>/<file_name>
    ann.write_text(json.dumps(doc))
    try:
        ds = load(ann)
    except DatasetError as e:
        assert str(ann) in str(e) or str(root) in str(e)
        return
    _well_formed(ds)
