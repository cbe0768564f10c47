"""evaluate all on a tiny dataset: the report folder, metrics.json, a self-contained index.html seen in Chromium."""
import json
import os
import re
import shutil
import subprocess

import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.pipeline import ConfigError, evaluate_all, load_config
from tomatovision.synth.generator import generate

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    generate(root / "ds", 8, seed=9, workers=1, progress=False)
    cfg = load_config().updated(data=str(root / "ds"), workers=2, resamples=200,
               models={"segmentation": ["cr-threshold"]},
               estimators={"masks": ["gt", "cr-threshold"], "approach": {"methods": ["ellipse", "sweep-3d"]},
                           "pose": {"theta_modes": ["metric", "conjugate"]},
                           "position": {"methods": ["bbox-mean", "cap-mean"], "regions": ["mask"]}},
               control={"controllers": ["hvsc-fuzzy"], "perception": ["oracle"], "trials": 6},
               real={"data": "tomato-real-v1", "models": ["cr-threshold"], "resamples": 20, "gallery": 3})
    path, doc, errors = evaluate_all(cfg, root / "reports", "r1", progress=False)
    return root, path, doc, errors


def test_report_folder_is_complete_and_moved_into_place(run):
    root, path, doc, errors = run
    assert errors == {}
    assert path == root / "reports" / "r1" and not list((root / "reports").glob(".*partial"))
    for f in ("metrics.json", "index.html", "summary.txt"):
        assert (path / f).is_file()
    assert (path / "estimators" / "gt" / "approach" / "per_fruit.csv").is_file()
    m = json.loads((path / "metrics.json").read_text())
    assert m["run"]["dataset"]["sha256"] and len(m["run"]["dataset"]["sha256"]) == 64
    assert m["run"]["config"]["workers"] == 2 and m["run"]["version"]
    assert "error" not in m["run"]["weights"]  # name -> sha256 of every shipped checkpoint ({} when none)
    assert {"models", "real", "estimators", "control"} <= set(m)
    real = m["real"]["cr-threshold"]["real"]  # real photos: box AP50 with an interval, recall at precision
    assert real["box_ap50"]["n_images"] == 139 and 0 <= real["box_ap50"]["value"] <= 1
    assert real["box_ap50"]["ci95"][0] <= real["box_ap50"]["value"] <= real["box_ap50"]["ci95"][1]
    assert (path / "real" / "cr-threshold" / "misses.png").is_file()
    assert 0 <= m["estimators"]["gt"]["approach"]["methods"]["sweep-3d"]["accuracy"]["overall"] <= 1
    assert m["control"]["hvsc-fuzzy"]["oracle"]["n"] == 6


def test_index_html_is_self_contained(run):
    html = (run[1] / "index.html").read_text()
    assert "data:image/png;base64," in html
    assert not re.search(r"""(src|href)=["']?(https?:|//|file:)""", html)  # nothing fetched from anywhere
    assert "Approach direction (masks: gt)" in html and "0.777" in html  # the paper's figure beside ours
    assert "Real photos: fruit boxes" in html and "cr-threshold: fruit box AP50 (tomato-real-v1/test)" in html


def test_an_existing_run_is_never_overwritten(run):
    root, path, doc, _ = run
    with pytest.raises(FileExistsError):
        evaluate_all(load_config().updated(data=str(root / "ds")), root / "reports", "r1", progress=False)


def test_bad_config_names_the_file_and_field(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text('datta = "x"\n')
    with pytest.raises(ConfigError, match=r"c.toml: datta: unknown key"):
        load_config(bad)
    res = CliRunner().invoke(main, ["evaluate", "all", "--config", str(bad)])
    assert res.exit_code == 2 and "datta" in res.output


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"), reason="Debian's chromium is not installed")
def test_headless_chromium_renders_the_report(run, tmp_path):
    assert CHROMIUM, "make test installs Debian's chromium for this test"
    shot = tmp_path / "report.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,2000", f"--screenshot={shot}",
                    (run[1] / "index.html").as_uri()], check=True, capture_output=True, timeout=120)
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (2000, 1280)
    assert img.std() > 20  # a rendered page with tables and plots, not a blank one
