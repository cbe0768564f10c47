"""Fingerprint and verify: a dataset regenerated on a simulated other CPU passes, a changed one fails naming what
changed; the cards' built datasets match their shipped fingerprints; built folders are readable by others."""
import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data.fingerprint import TOLERANCES, fingerprint, read_fingerprint, verify, write_fingerprint
from tomatovision.synth.generator import generate

SEED, FRAMES = 3, 6


def other_cpu_env() -> dict:
    """Environment variables that make this CPU take other SIMD paths (OpenCV, NumPy) and another OpenBLAS
    kernel: what a different machine changes (docs/format.md). Toggled against this process's own environment,
    so that the child always takes the other path (under OPENCV_CPU_DISABLE=AVX2 the child gets AVX2 back)."""
    from numpy._core import _multiarray_umath as mu

    npy = [t for t in mu.__cpu_dispatch__ if mu.__cpu_features__.get(t) and t not in ("X86_V2", "X86_V3")]
    other = {"OPENCV_CPU_DISABLE": "AVX2", "OPENBLAS_CORETYPE": "Sandybridge",
             "NPY_DISABLE_CPU_FEATURES": " ".join(npy)}
    env = dict(os.environ)
    for k, v in other.items():
        if k in env:
            del env[k]
        elif v:
            env[k] = v
    return env


def opencv_paths_differ() -> bool:
    """This CPU has AVX2 (NumPy reads the hardware; OpenCV's own answer follows OPENCV_CPU_DISABLE), so the parent
    and the child of ``other_cpu_env`` run different OpenCV kernels."""
    from numpy._core import _multiarray_umath as mu

    return bool(mu.__cpu_features__.get("AVX2"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("fp")
    generate(root / "ds", FRAMES, seed=SEED, workers=2, progress=False)
    fp = fingerprint(root / "ds")
    write_fingerprint(fp, root / "ref.fingerprint.json.gz")
    return root / "ds", root / "ref.fingerprint.json.gz", fp


@pytest.fixture(scope="module")
def other_cpu(built, tmp_path_factory):
    out = tmp_path_factory.mktemp("other") / "ds"
    code = f"from tomatovision.synth.generator import generate; generate({str(out)!r}, {FRAMES}, seed={SEED}, " \
           f"workers=1, progress=False)"
    subprocess.run([sys.executable, "-c", code], env=other_cpu_env(), check=True, capture_output=True)
    return out


def mutated(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    doc = json.loads((dst / "annotations.json").read_text())
    edit(doc)
    (dst / "annotations.json").write_text(json.dumps(doc))
    return dst


def test_a_dataset_verifies_against_its_own_fingerprint(built):
    root, ref, fp = built
    v = verify(root, ref)
    assert v.ok and all(c.summary.startswith("identical") for c in v.checks), str(v)
    assert fp["counts"]["images"] == FRAMES and fp["counts"]["fruit_labels"] > 10
    assert read_fingerprint(ref)["labels_sha256"] == fp["labels_sha256"]
    assert gzip.decompress(ref.read_bytes())  # written compressed


def test_other_cpu_regeneration_passes_verify(built, other_cpu):
    root, ref, _ = built
    v = verify(other_cpu, ref)
    assert v.ok, str(v)
    pixels = verify(other_cpu, root)  # against the folder: pixel by pixel too
    assert pixels.ok, str(pixels)
    names = {c.name: c for c in pixels.checks}
    assert names["labels"].summary.startswith("identical") and names["mask pixels"].summary == "identical"
    if opencv_paths_differ():  # the simulation really took another path: bytes moved
        assert names["RGB pixels"].summary != "identical", "OPENCV_CPU_DISABLE=AVX2 changed no pixel"
        rgb = sorted((root / "rgb").glob("*.png"))
        assert any(p.read_bytes() != (other_cpu / "rgb" / p.name).read_bytes() for p in rgb)


def _first_fruit(doc: dict) -> dict:
    return next(a for a in doc["annotations"] if "fruit_3d" in a)


def test_moving_one_fruit_by_1mm_fails_naming_it(built, tmp_path):
    root, ref, _ = built

    def move(doc):
        a = _first_fruit(doc)
        a["fruit_3d"]["center"][0] += 0.001
        move.fid = a["fruit_id"]

    v = verify(mutated(root, tmp_path / "m", move), ref)
    assert not v.ok and [c.name for c in v.failed] == ["geometry"]
    assert any(f"fruit {move.fid}" in d and "center" in d for d in v.failed[0].details), str(v)


def test_flipping_one_approach_label_fails_naming_it(built, tmp_path):
    root, ref, _ = built

    def flip(doc):
        a = _first_fruit(doc)
        a["fruit_3d"]["approach"] = "left" if a["fruit_3d"]["approach"] != "left" else "right"
        flip.fid = a["fruit_id"]

    v = verify(mutated(root, tmp_path / "f", flip), ref)
    assert not v.ok and "labels" in [c.name for c in v.failed]
    assert any(f"fruit label {flip.fid}" in d and "approach" in d for d in v.failed[0].details), str(v)


def test_dropping_one_instance_fails_naming_it(built, tmp_path):
    root, ref, _ = built

    def drop(doc):
        k = next(i for i, a in enumerate(doc["annotations"]) if a["category_id"] == 2)  # a peduncle
        drop.image = doc["annotations"].pop(k)["image_id"]

    v = verify(mutated(root, tmp_path / "d", drop), ref)
    labels = next(c for c in v.checks if c.name == "labels")
    assert not labels.ok
    assert any(f"image {drop.image} peduncle" in d and "missing" in d for d in labels.details), str(v)


def test_a_mask_grown_by_a_few_percent_fails(built, tmp_path):
    from tomatovision.instances import Instance

    root, ref, _ = built

    def grow(doc):
        a = max((a for a in doc["annotations"] if a["category_id"] == 1), key=lambda a: a["area"])
        from pycocotools import mask as mu

        m = mu.decode({**a["segmentation"], "counts": a["segmentation"]["counts"].encode()}).astype(bool)
        big = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        inst = Instance.from_mask("fruit", big)
        a.update(segmentation=inst.rle, area=inst.area, bbox=list(inst.bbox))

    v = verify(mutated(root, tmp_path / "g", grow), ref)
    assert "masks" in [c.name for c in v.failed], str(v)


def test_a_brighter_image_region_fails_rgb(built, tmp_path):
    root, ref, _ = built
    dst = mutated(root, tmp_path / "b", lambda doc: None)
    p = dst / "rgb" / "000002.png"
    img = cv2.imread(str(p))
    img[:120, :160] = np.clip(img[:120, :160].astype(int) + 1, 0, 255).astype(np.uint8)  # one block, +1 level
    cv2.imwrite(str(p), img)
    v = verify(dst, ref)
    assert [c.name for c in v.failed] == ["RGB"] and "image 2" in v.failed[0].details[0], str(v)
    assert TOLERANCES["rgb_block_mean"] < 1


def test_cli_verify_exit_codes(built, tmp_path):
    root, ref, _ = built
    ok = CliRunner().invoke(main, ["dataset", "verify", str(root), "--against", str(ref)])
    assert ok.exit_code == 0 and "verify: within tolerance" in ok.output, ok.output

    def recategorise(doc):
        f = _first_fruit(doc)["fruit_3d"]
        f["category"] = "III" if f["category"] != "III" else "I"

    bad = mutated(root, tmp_path / "x", recategorise)
    res = CliRunner().invoke(main, ["dataset", "verify", str(bad), "--against", str(ref)])
    assert res.exit_code == 1 and "labels" in res.output and "category" in res.output, res.output
    res = CliRunner().invoke(main, ["dataset", "verify", str(root)])  # no card, no --against
    assert res.exit_code == 2 and "--against" in res.output


def test_cli_fingerprint_refuses_to_overwrite(built, tmp_path):
    root, ref, _ = built
    res = CliRunner().invoke(main, ["dataset", "fingerprint", str(root), "--out", str(ref)])
    assert res.exit_code == 1 and "refusing to overwrite" in res.output


def test_card_build_verifies_and_is_readable_by_others(tmp_path, monkeypatch):
    """A tiny card built into a fresh cache: folders 0755 and files 0644 under umask 022, verified on build."""
    from tomatovision.data import cards

    monkeypatch.setenv("TOMATOVISION_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(cards, "CARDS_DIR", tmp_path)
    (tmp_path / "tiny-card.yaml").write_text("name: tiny-card\ngenerator: {camera: d405}\nseed: 5\nframes: 3\n"
                                             "splits: {train: 1.0}\n")
    old = os.umask(0o022)
    try:
        runner = CliRunner()
        first = runner.invoke(main, ["dataset", "build", "tiny-card", "--no-progress"])
        assert first.exit_code == 0 and "no fingerprint" in first.output, first.output
        wrote = runner.invoke(main, ["dataset", "fingerprint", "tiny-card", "--write"])
        assert wrote.exit_code == 0 and (tmp_path / "tiny-card.fingerprint.json.gz").is_file(), wrote.output
        again = runner.invoke(main, ["dataset", "build", "tiny-card", "--force", "--no-progress"])
        assert again.exit_code == 0 and "matches its fingerprint" in again.output, again.output
    finally:
        os.umask(old)
    built_dir = tmp_path / "cache" / "tiny-card"
    assert built_dir.stat().st_mode & 0o777 == 0o755
    assert (built_dir / "rgb").stat().st_mode & 0o777 == 0o755
    assert (built_dir / "annotations.json").stat().st_mode & 0o777 == 0o644
    assert (built_dir / "rgb" / "000001.png").stat().st_mode & 0o777 == 0o644

    from tomatovision.data.provenance import dataset_provenance

    assert dataset_provenance(built_dir)["card_match"] is True
    doc = json.loads((built_dir / "annotations.json").read_text())
    _first_fruit(doc)["fruit_3d"]["approach"] = "blocked" if _first_fruit(doc)["fruit_3d"]["approach"] != "blocked" \
        else "front"
    (built_dir / "annotations.json").write_text(json.dumps(doc))
    bad = CliRunner().invoke(main, ["dataset", "build", "tiny-card", "--no-progress"])  # output: stdout + stderr
    assert bad.exit_code == 1 and "approach" in bad.output and "what to do" in bad.output, bad.output
    assert dataset_provenance(built_dir, warn=False)["card_match"] is False
