"""The generator's photo style (sim-to-real): deterministic frames of a 1024 x 768 camera with trusses of many
fruits, unlabelled clutter and JPEG coding, that meet the described real photos' targets where v1 does not."""
from pathlib import Path

import numpy as np
import pytest

from tomatovision.data import load
from tomatovision.data.fingerprint import verify
from tomatovision.data.realism import measure
from tomatovision.synth.generator import generate, make_frame


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    out = tmp_path_factory.mktemp("photo") / "ds"
    generate(out, 8, seed=11, camera="phone", z_range=(0.2, 1.1), workers=2, progress=False, style="photo")
    return out


REFERENCE = Path(__file__).with_name("photo_seed11_frames8.fingerprint.json.gz")  # tomatovision dataset fingerprint


def test_photo_output_matches_the_reference_fingerprint(photo):
    """Any machine (JPEG coding and the depth-of-field blur included): labels exactly, pixels within tolerance."""
    v = verify(photo, REFERENCE)
    assert v.ok, f"photo-style output changed: {v}"


def test_photo_frames_are_deterministic_and_label_only_plant_parts():
    a = make_frame(5, 3, "phone", 1, (0.2, 1.1), style="photo")
    b = make_frame(5, 3, "phone", 1, (0.2, 1.1), style="photo")
    assert a[0].rgb.shape == (768, 1024, 3) and np.array_equal(a[0].rgb, b[0].rgb)
    assert np.array_equal(a[0].depth, b[0].depth) and len(a[1]) == len(b[1])
    assert {i.class_name for i in a[1]} <= {"fruit", "peduncle", "main_stem", "calyx", "leaf"}  # no clutter
    v1 = make_frame(5, 3, "phone", 1, (0.2, 1.1))
    assert not np.array_equal(v1[0].rgb, a[0].rgb)


def test_photo_card_meets_the_described_real_photos_and_v1_does_not(photo, tmp_path):
    ds = load(photo)
    assert ds.doc["info"]["style"] == "photo" and len(ds) == 8
    rep = measure(ds, name="photo")
    t = rep.targets()
    assert t["fruits_per_image"]["ok"] and t["jpeg_blockiness"]["ok"], str(rep)
    assert rep.fruits["fruit_px_p90"] > 80 and rep.fruits["fruit_px_p10"] < 40
    generate(tmp_path / "v1", 4, seed=11, workers=1, progress=False)
    t1 = measure(load(tmp_path / "v1")).targets()
    assert not t1["fruits_per_image"]["ok"] and not t1["jpeg_blockiness"]["ok"]


def test_unknown_style_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown generator style 'cartoon'"):
        generate(tmp_path / "x", 1, style="cartoon", progress=False)
    assert not (tmp_path / "x").exists()
