"""The chain a research group runs on its own recording, one command per step, end to end:
record (a ROS 1 bag, colour + aligned depth + camera_info) -> ``dataset import bag`` -> ``predict`` ->
``review`` (the real command, two predictions accepted by clicking in headless Chromium) -> ``evaluate``."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("rosbags")
pytest.importorskip("fastapi")
pytest.importorskip("playwright")

from review.browser import CHROMIUM, accept_predictions_in_browser, free_port  # noqa: E402
from tests.chain.recording import synth_frames, write_frames_bag  # noqa: E402

TV = [sys.executable, "-c", "from tomatovision.cli import main; main()"]


def step(times: dict, name: str, *args, cwd: Path) -> str:
    """One user command in a fresh process (as typed in a shell); its output; the time it took in ``times``."""
    t0 = time.perf_counter()
    r = subprocess.run([*TV, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    times[name] = round(time.perf_counter() - t0, 2)
    assert r.returncode == 0, f"{name}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r.stdout


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is needed (make chromium)")
def test_recording_to_numbers(tmp_path):
    times: dict[str, float] = {}
    write_frames_bag(tmp_path / "rec.bag", synth_frames(3))
    step(times, "import", "dataset", "import", "bag", "rec.bag", "--out", "rec", cwd=tmp_path)
    out = step(times, "predict", "predict", "rec", "--model", "two-stage", "--score-threshold", "0.5",
               "--no-progress", "--out", "pred", cwd=tmp_path)
    assert "review rec --predictions pred/predictions.json" in out
    fruits = json.loads((tmp_path / "pred" / "fruits.json").read_text())
    assert len(fruits) >= 3 and sum(f["center_m"] is not None for f in fruits) >= 0.8 * len(fruits)

    port = free_port()
    t0 = time.perf_counter()
    srv = subprocess.Popen([*TV, "review", "rec", "--predictions", "pred/predictions.json", "--port", str(port),
                            "--labeller", "chain-test"], cwd=tmp_path, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        url = f"http://127.0.0.1:{port}"
        for _ in range(300):
            try:
                urllib.request.urlopen(url + "/", timeout=1).close()
                break
            except OSError:
                assert srv.poll() is None, srv.stdout.read()
                time.sleep(0.1)
        ids = accept_predictions_in_browser(url, 2)
    finally:
        srv.terminate()
        srv.wait(10)
    times["review (start, accept 2)"] = round(time.perf_counter() - t0, 2)
    doc = json.loads((tmp_path / "rec" / "annotations.json").read_text())
    accepted = [a for a in doc["annotations"] if a["id"] in ids]
    assert len(accepted) == 2 and all(a["label_source"] == "prediction" and a["labeller"] == "chain-test"
                                      for a in accepted)
    assert all(a["estimated_3d"]["label_source"] == "estimated" and "fruit_3d" not in a for a in accepted)
    assert (tmp_path / "rec" / "annotations.json.bak").exists()  # the file as imported, kept

    out = step(times, "evaluate", "evaluate", "detection", "--data", "rec", "--split", "all", "--predictions",
               "pred/predictions.json", "--out", "ev", cwd=tmp_path)
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert "fruit" in out and json.dumps(m).count('"n_gt": 2') >= 1
    # the estimators are not scored against their own estimates: a clear refusal, not a number
    r = subprocess.run([*TV, "evaluate", "position", "--data", "rec", "--split", "all", "--out", "pos"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1 and "estimated_3d" in r.stderr and "circular" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "pos").exists()
    print("\nchain timings (s):", json.dumps(times))
