"""weights/manifest.json: validation, look-up rules, defaults, sha256 helper."""
from __future__ import annotations

import hashlib

import pytest

from tomatovision.models import weights as W


def entry(name, model="faster-rcnn", default=False, file=None):
    return {"name": name, "model": model, "file": file or f"{name}.pt", "architecture": "a", "classes": ["fruit"],
            "input_size": 384, "dataset": {"card": "c", "split": "train"}, "command": "x", "sha256": "0" * 64,
            "metrics": {}, "default": default}


def test_manifest_roundtrip_and_defaults(tmp_path):
    assert W.read_manifest(tmp_path) == [] and W.default_entry("faster-rcnn", tmp_path) is None
    W.write_entry(entry("a"), tmp_path)
    assert W.default_entry("faster-rcnn", tmp_path)["name"] == "a"  # the only one
    W.write_entry(entry("b", default=True), tmp_path)
    W.write_entry(entry("c", default=True), tmp_path)  # a new default unsets the old one
    assert W.default_entry("faster-rcnn", tmp_path)["name"] == "c"
    assert [e["name"] for e in W.read_manifest(tmp_path) if e.get("default")] == ["c"]
    W.write_entry(entry("y", model="yolo-seg"), tmp_path)
    assert W.default_entry("yolo-seg", tmp_path)["name"] == "y"
    with pytest.raises(W.WeightsError, match="for model 'yolo-seg', not 'faster-rcnn'"):
        W.resolve("faster-rcnn", "y", tmp_path)
    (tmp_path / "c.pt").write_bytes(b"abc")
    p, e = W.resolve("faster-rcnn", tmp_path / "c.pt", tmp_path)  # a path that the manifest lists
    assert e["name"] == "c" and W.sha256(p) == hashlib.sha256(b"abc").hexdigest()
    with pytest.raises(W.WeightsError, match="sha256 .* differs"):
        W.verify(p, e)


def test_malformed_manifest(tmp_path):
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(W.WeightsError, match="manifest.json: not valid JSON"):
        W.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{"weights": [{"name": "x"}]}')
    with pytest.raises(W.WeightsError, match=r"weights\[0\]: missing \['model', 'file'"):
        W.read_manifest(tmp_path)
    with pytest.raises(W.WeightsError, match="missing"):
        W.write_entry({"name": "x"}, tmp_path)


def test_a_copy_of_a_shipped_checkpoint_gets_its_manifest_checks(tmp_path):
    """--weights PATH: a file whose sha256 is a manifest entry's is that entry (operating threshold, classes);
    a changed copy matches none: its sha256 is recorded and the default threshold is announced."""
    import shutil
    import warnings

    from tomatovision.models import get

    entry = W.default_entry("faster-rcnn")
    if entry is None or not (W.weights_dir() / entry["file"]).is_file():
        pytest.skip("no shipped faster-rcnn weights")
    copy = tmp_path / "elsewhere.pt"
    shutil.copy(W.weights_dir() / entry["file"], copy)
    m = get("faster-rcnn", weights=copy)
    d = m.describe()
    assert d["weights_entry"] == entry["name"] and d["weights_sha256"] == entry["sha256"]
    assert m.score_threshold == pytest.approx(entry["score_threshold"])
    assert d["score_threshold_source"] == f"manifest entry {entry['name']!r}"

    changed = tmp_path / "changed.pt"
    raw = bytearray(copy.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # one flipped bit inside the tensor data
    changed.write_bytes(bytes(raw))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            m2 = get("faster-rcnn", weights=changed)
        except W.WeightsError:
            return  # refused outright: as good
    d2 = m2.describe()
    assert d2["weights_entry"] is None and d2["weights_sha256"] == W.sha256(changed) != entry["sha256"]
    assert d2["score_threshold_source"] in ("default", "checkpoint metadata")
    if d2["score_threshold_source"] == "default":
        assert any("matches no manifest entry" in str(w.message) for w in caught)
