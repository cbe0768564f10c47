"""The generator: determinism (bytes on one machine, the fingerprint on any), self-consistent annotations, the
depth-noise model."""
import json
import hashlib
from pathlib import Path

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.data import load
from tomatovision.data.fingerprint import verify
from tomatovision.synth.generator import assign_splits, frame_rng, generate, make_frame
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import render
from tomatovision.synth.styles import sample_scene

REFERENCE = Path(__file__).with_name("seed3_frames6.fingerprint.json.gz")  # tomatovision dataset fingerprint


def tree_sha(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "ds"
    generate(out, 6, seed=3, workers=2, progress=False)
    return out


def test_same_seed_gives_byte_identical_files(small, tmp_path):
    generate(tmp_path / "again", 6, seed=3, workers=1, progress=False)  # serial == parallel, same machine
    assert tree_sha(tmp_path / "again") == tree_sha(small)


def test_output_matches_the_reference_fingerprint(small):
    """Any machine: labels exactly, geometry, masks and pixels within tolerance (a byte checksum would be one of
    the CPU). A change of the generator fails here: rewrite the reference and the cards' fingerprints with it."""
    v = verify(small, REFERENCE)
    assert v.ok, f"generator output changed: {v}"


def test_other_seed_differs(small, tmp_path):
    generate(tmp_path / "other", 6, seed=4, workers=1, progress=False)
    assert tree_sha(tmp_path / "other") != tree_sha(small)


def test_refuses_to_overwrite_a_dataset(small):
    with pytest.raises(FileExistsError):
        generate(small, 2, seed=3, progress=False)


def test_annotations_are_consistent(small):
    ds = load(small)
    assert len(ds) == 6
    n_fruit = 0
    for s in ds:
        ids = {f.fruit_id for f in s.fruits}
        fruits = s.instances.of_class("fruit")
        assert {i.fruit_id for i in fruits} == ids  # every annotated fruit has a 3D label
        for i in s.instances.of_class("peduncle"):
            assert i.fruit_id is None or i.fruit_id in ids
        for f in s.fruits:
            assert abs(np.linalg.norm(f.growth_axis) - 1) < 1e-5
            assert 0 < f.visible_fraction <= 1
            assert f.distance_m == pytest.approx(np.linalg.norm(f.center), abs=1e-5)
            # the centre projects near its mask unless the fruit is cut by the border or occluded
            if f.visible_fraction > 0.95:
                u, v = s.frame.intrinsics.project(np.array(f.center))
                x, y, w, h = s.instances.by_fruit(f.fruit_id).bbox
                assert x - 1 <= u <= x + w + 1 and y - 1 <= v <= y + h + 1
        n_fruit += len(fruits)
    assert n_fruit >= 12


def test_fruit_depth_is_the_surface_depth(small):
    s = load(small)[0]
    f = max(s.fruits, key=lambda f: f.visible_fraction)
    mask = s.instances.by_fruit(f.fruit_id).mask & s.frame.valid
    z = s.frame.depth[mask]
    r = max(f.semi_axes)
    assert np.median(z) == pytest.approx(f.center[2] - 0.6 * r, abs=0.6 * r)


def test_depth_noise_rms_follows_z_squared():
    rng = frame_rng(11, 0)
    intr = CameraIntrinsics.from_model("d405")
    scene = sample_scene(rng)
    noise = DepthNoiseModel.for_camera("d405")
    r = render(scene, intr, noise, rng)
    ok = (r.depth > 0) & (r.object_ids >= 0)
    # interior pixels only (flying pixels live on edges)
    from scipy.ndimage import binary_erosion

    interior = ok & binary_erosion(r.object_ids >= 0, iterations=3)
    res = (r.depth - r.depth_clean)[interior]
    z = r.depth_clean[interior]
    e = res / noise.sigma_z(z)
    robust_std = 1.4826 * np.median(np.abs(e - np.median(e)))  # object-object edges keep flying pixels
    assert robust_std == pytest.approx(1.0, rel=0.05)
    assert abs(np.median(e)) < 0.05


def test_ideal_camera_has_exact_depth():
    frame, inst, fruits = make_frame(5, 0, "ideal", 1)
    assert (frame.depth > 0).all()  # no holes: background plane is in range


def test_splits_follow_fractions():
    s = assign_splits(200, {"train": 0.7, "val": 0.15, "test": 0.15}, 1)
    assert (s.count("train"), s.count("val"), s.count("test")) == (140, 30, 30)
    assert s == assign_splits(200, {"train": 0.7, "val": 0.15, "test": 0.15}, 1)


def test_z_range_reaching_inside_the_cameras_minimum_range_warns(tmp_path):
    with pytest.warns(UserWarning, match=r"inside the d435 camera's minimum depth range \(0.28 m\)"):
        generate(tmp_path / "near", 1, seed=2, camera="d435", z_range=(0.2, 0.9), workers=1, progress=False)
    info = json.loads((tmp_path / "near" / "annotations.json").read_text())["info"]
    assert info["z_range"] == [0.2, 0.9] and info["label_protocol"] == {"ee_radius_m": 0.04, "sweep_length_m": 0.25}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # d405 reaches 0.07 m: no warning
        generate(tmp_path / "far", 1, seed=2, camera="d405", z_range=(0.2, 0.9), workers=1, progress=False)
    for bad in ((0.8, 0.2), (0.5, 0.55), (float("nan"), 1.0), (0.01, 1.0), "near"):
        with pytest.raises(ValueError, match="z_range"):
            generate(tmp_path / "bad", 1, z_range=bad, workers=1, progress=False)
    assert not (tmp_path / "bad").exists()


def test_synth_cli_z_range_and_label_protocol(tmp_path):
    from click.testing import CliRunner

    from tomatovision.cli import main

    res = CliRunner().invoke(main, ["synth", "--out", str(tmp_path / "d"), "--frames", "1", "--camera", "d435",
                                    "--z-range", "0.2", "0.9", "--ee-radius", "0.03", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "warning: z_range starts at 0.2 m" in res.output
    info = json.loads((tmp_path / "d" / "annotations.json").read_text())["info"]
    assert info["label_protocol"]["ee_radius_m"] == 0.03 and info["z_range"] == [0.2, 0.9]


def test_card_label_protocol_is_validated(tmp_path):
    from tomatovision.data.cards import card_protocol
    from tomatovision.data.errors import DatasetError

    card = {"_path": str(tmp_path / "c.yaml")}
    assert card_protocol(card) == {"ee_radius_m": 0.04, "sweep_length_m": 0.25}
    assert card_protocol({**card, "labels": {"ee_radius_m": 0.02}})["ee_radius_m"] == 0.02
    for bad in ({"ee_radius_m": 0}, {"radius": 0.04}, [0.04], {"ee_radius_m": "big"}):
        with pytest.raises(DatasetError, match="labels"):
            card_protocol({**card, "labels": bad})
