"""Training packs for an accelerator: targets kept exactly, images within their coding error, the size budget
kept, bad packs refused naming the file, and tools/device_train.sh trains from one (here on the CPU) with
nothing the device image lacks."""
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tomatovision.data import DatasetError
from tomatovision.paths import REPO
from tomatovision.synth.generator import generate
from tomatovision.training.pack import load_pack, pack
from tomatovision.training.stem_seg import load_frames


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("pack") / "ds"
    generate(root, 4, seed=6, workers=1, progress=False, splits={"train": 1.0})
    return root


def test_pack_round_trip_and_budget(ds, tmp_path):
    meta = pack(ds, tmp_path / "p.tvpack", budget_mb=50)
    xs, ys, _ = load_frames(ds, "train", fruit=True, fruit_instances=True)
    px, py, m = load_pack(tmp_path / "p.tvpack")
    assert m["frames"] == meta["frames"] == 4 and m["fruit_instances"] and len(px) == 4
    assert sorted(i for _, i in m["sources"]) == [0, 1, 2, 3]
    for (_, k), b, lb in zip(m["sources"], px, py):
        a, la = xs[k], ys[k]
        assert np.array_equal(la, lb)  # the targets exactly
        assert np.abs(a[3].astype(np.float32) - b[3].astype(np.float32)).max() <= 0.5 / 255 + 1e-3
        assert np.abs(a[:3].astype(np.float32) - b[:3].astype(np.float32)).mean() < 0.02  # JPEG q92
    one = os.path.getsize(tmp_path / "p.tvpack") / 4
    small = pack(ds, tmp_path / "s.tvpack", budget_mb=2.5 * one / 2**20)
    assert 1 <= small["frames"] < 4 and os.path.getsize(tmp_path / "s.tvpack") <= 2.5 * one + 4096
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        pack(ds, tmp_path / "s.tvpack")
    with pytest.raises(ValueError, match="ends in .tvpack"):
        pack(ds, tmp_path / "s.zip")


def test_bad_packs_are_refused_naming_the_file(tmp_path):
    (tmp_path / "junk.tvpack").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="junk.tvpack"):
        load_pack(tmp_path / "junk.tvpack")
    with zipfile.ZipFile(tmp_path / "old.tvpack", "w") as z:
        z.writestr("meta.json", '{"format": "other"}')
    with pytest.raises(DatasetError, match="meta.json:format"):
        load_pack(tmp_path / "old.tvpack")


def test_training_cli_imports_nothing_the_device_image_lacks():
    code = ("import sys, importlib.abc, runpy\n"
            "class B(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name.split('.')[0] in {'pydantic', 'open3d', 'faster_coco_eval', 'ray', 'fastapi'}:\n"
            "            raise ImportError('blocked ' + name)\n"
            "sys.meta_path.insert(0, B())\n"
            "sys.argv = ['train', 'stem-seg', '--help']\n"
            "runpy.run_module('tomatovision.cli.train', run_name='__main__')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0 and "--fruit-instances" in r.stdout, r.stderr


def test_device_script_trains_from_a_pack(ds, tmp_path):
    pack(ds, tmp_path / "t.tvpack")
    env = {**os.environ, "OUT": str(tmp_path / "out"), "PACK": str(tmp_path / "t.tvpack"), "DEVICE": "cpu",
           "EPOCHS": "2", "STEPS": "1", "BATCH": "2", "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    (tmp_path / "out").mkdir()
    r = subprocess.run(["bash", "tools/device_train.sh"], cwd=REPO, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    from tomatovision.models import get

    m = get("unet-seg", weights=tmp_path / "out" / "model.pt", score_threshold=0.5)
    assert m.meta["fruit_instances"] and m.meta["device"] == "cpu" and m.meta["dataset"].endswith("t.tvpack")
    assert (tmp_path / "out" / "train.log").read_text().count("epoch") == 2


def test_spread_order_prefixes_cover_the_split():
    from tomatovision.training.pack import spread_order

    for n in (1, 3, 7, 280):
        assert sorted(spread_order(n)) == list(range(n))
    first = spread_order(280)[:8]
    assert max(first) >= 240 and min(first) == 0 and len({i // 35 for i in first}) == 8  # one per eighth
