"""yolo-seg: optional extra (clear install message without it) and fully offline (no socket connect) with it."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from tomatovision.models import ModelError, get, info
from tomatovision.models import yolo_seg

needs_ultralytics = pytest.mark.skipif(not yolo_seg.ultralytics_available(), reason="ultralytics not installed")


def test_without_ultralytics_says_how_to_install(monkeypatch):
    monkeypatch.setattr(yolo_seg, "ultralytics_available", lambda: False)
    with pytest.raises(ModelError, match="make yolo.*--no-deps ultralytics"):
        get("yolo-seg")
    assert info("yolo-seg")["status"].startswith("not installed: ") and "AGPL" in info("yolo-seg")["status"]
    assert info("cr-threshold")["status"] == "ready"  # everything else works without it


OFFLINE_SCRIPT = textwrap.dedent("""
    import json, socket, sys
    calls = []
    def refuse(*a, **k):
        calls.append(repr(a[1:] or a))
        raise OSError("network blocked by the test")
    socket.socket.connect = refuse
    socket.socket.connect_ex = refuse
    socket.create_connection = refuse
    socket.getaddrinfo = refuse
    import numpy as np
    from tomatovision.models import get
    from tomatovision.training.yolo_seg import train
    m = get("yolo-seg", untrained=True, imgsz=64)
    pred = m.predict(np.zeros((72, 96, 3), np.uint8))
    p = train(sys.argv[1], sys.argv[2], epochs=1, imgsz=64, batch=2, progress=False)
    m2 = get("yolo-seg", weights=p, imgsz=64)
    import torch
    p2 = train(sys.argv[1], sys.argv[2] + "-ft", epochs=1, imgsz=64, batch=2, progress=False, weights=p)
    conv = [torch.load(q, map_location="cpu", weights_only=False)["model"].state_dict()["model.0.conv.weight"].float()
            for q in (p, p2)]
    change = float((conv[1] - conv[0]).norm() / conv[0].norm())
    from ultralytics import settings
    import os
    print(json.dumps({"calls": calls, "n": len(pred), "names": m2.yolo.names, "sync": settings["sync"],
                      "change": change,
                      "env": [os.environ.get(k) for k in ("YOLO_OFFLINE", "YOLO_AUTOINSTALL", "YOLO_CONFIG_DIR")]}))
""")


@needs_ultralytics
def test_offline_predict_and_train(tiny_dataset, tmp_path):
    ds = tiny_dataset()
    env = {k: v for k, v in os.environ.items() if not k.startswith("YOLO_")}
    cfg = tmp_path / "ucfg"
    env["YOLO_CONFIG_DIR"] = str(cfg)
    r = subprocess.run([sys.executable, "-c", OFFLINE_SCRIPT, str(ds.root), str(tmp_path / "run")], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["calls"] == []  # not one connection attempt
    assert out["change"] < 0.2  # the fine-tune started from the given weights (a fresh init differs by ~1.4)
    assert out["names"] == {"0": "fruit", "1": "peduncle", "2": "main_stem"}
    assert out["sync"] is False and out["env"] == ["1", "0", str(cfg)]
    assert (cfg / "Arial.ttf").is_file() and (tmp_path / "run" / "model.pt").is_file()
    rec = json.loads((tmp_path / "run-ft" / "train_meta.json").read_text())  # what `models publish` records
    assert rec["init_weights"] == str(tmp_path / "run" / "model.pt") and rec["dataset"] == str(ds.root)
    from tomatovision.training.publish import init_stage, run_record

    assert run_record(tmp_path / "run-ft" / "model.pt")["train_time_s"] > 0
    stage = init_stage(rec["init_weights"])
    assert stage["init_weights"] is None and stage["command"] == "" and stage["dataset"] == str(ds.root)


@needs_ultralytics
def test_a_users_checkpoint_with_its_own_class_names_loads_with_a_class_map(tmp_path):
    """Any ultralytics segmentation checkpoint: names that are not ours need --classes / classes=."""
    import torch

    from tomatovision.models import get
    from tomatovision.models.weights import WeightsError

    from tomatovision.models import weights as W

    shipped = W.weights_dir() / W.default_entry("yolo-seg")["file"]
    ck = torch.load(shipped, map_location="cpu", weights_only=False)  # an ultralytics checkpoint dict
    ck["model"].names = {0: "tomato", 1: "stalk", 2: "stem"}  # as another group would have named them
    path = tmp_path / "theirs.pt"
    torch.save(ck, path)
    with pytest.raises(WeightsError, match="are not ours"):
        get("yolo-seg", weights=path, imgsz=64)
    mine = get("yolo-seg", weights=path, imgsz=64, classes="tomato=fruit,stem=main_stem,stalk=-")
    assert mine.labels == {0: "fruit", 2: "main_stem"} and mine.classes == ("fruit", "main_stem")
    import numpy as np

    assert all(i.class_name in ("fruit", "main_stem") for i in mine.predict(np.zeros((72, 96, 3), np.uint8)))
