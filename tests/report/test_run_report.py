"""evaluate all on a tiny dataset: the report folder, metrics.json, a self-contained index.html seen in Chromium."""
import json
import os
import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path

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
               control={"controllers": ["pbvs", "hvsc-fuzzy"], "perception": ["oracle"], "trials": 6},
               real={"data": "tomato-real-v1", "models": ["cr-threshold"], "resamples": 20, "gallery": 3})
    from tomatovision.data import loader, provenance

    opened = {"load": Counter(), "provenance": Counter()}  # per dataset folder: issue 24, each opened once per run
    read, prov = loader.read_coco_json, provenance.dataset_provenance

    def counted_read(path, *a, **kw):
        opened["load"][Path(path).resolve().parent] += 1
        return read(path, *a, **kw)

    def counted_prov(ds_root, *a, **kw):
        opened["provenance"][Path(ds_root).resolve()] += 1
        return prov(ds_root, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loader, "read_coco_json", counted_read)
        mp.setattr(provenance, "dataset_provenance", counted_prov)
        path, doc, errors = evaluate_all(cfg, root / "reports", "r1", progress=False)
    return root, path, doc, errors, opened


def test_each_dataset_is_opened_once_per_run(run):
    """One evaluate all (models, real photos, estimators, control): the run's dataset and the real set are each
    read once and their provenance computed once, shared by every stage and pass (issue 24)."""
    root, opened = run[0], run[4]
    ds = (root / "ds").resolve()
    assert opened["load"][ds] == 1 and opened["provenance"][ds] == 1, opened
    assert all(n == 1 for n in opened["load"].values()), opened["load"]
    assert all(n == 1 for n in opened["provenance"].values()), opened["provenance"]
    from tomatovision.report.context import run_context

    run_doc = run[2]["run"]  # the report knows the data is synthetic from provenance, without a further read
    assert run_doc["dataset"]["generator"] == "tomatovision.synth" and run_context(run_doc).synthetic


def test_report_folder_is_complete_and_moved_into_place(run):
    root, path, doc, errors = run[:4]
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
    assert not re.search(r"""src=["']?(https?:|//|file:)""", html)  # nothing fetched from anywhere
    links = re.findall(r"""href=["']?((?:https?:|//|file:)[^"' >]*)""", html)  # only links into the review page
    assert links and all(re.fullmatch(r"http://127\.0\.0\.1:8765/#frame=\d+", u) for u in links)
    assert "Approach direction (masks: gt)" in html and "0.777" in html  # the paper's figure beside ours
    assert "Real photos: fruit boxes" in html and "cr-threshold: fruit box AP50 (tomato-real-v1/test)" in html


def test_summary_box_and_rows_follow_the_run(run):
    root, path, doc, _ = run[:4]
    html = (path / "index.html").read_text()
    assert html.index("id=summary") < html.index("<nav>")
    text = (path / "summary.txt").read_text()
    assert text.index("SUMMARY") < text.index("stage ")
    assert f"data: dataset {root / 'ds'}, split test, 1 frame\n" in text  # 8 synthetic frames, 15 % test
    c = doc["control"]
    for line in ("control: harvest success of pbvs, hvsc-fuzzy (oracle perception), 6 simulated trials each",
                 "approach: direction accuracy of ellipse, sweep-3d on gt masks"):
        assert line in text
    rows = {re.split(r"\s{2,}", line)[1]: line for line in text.splitlines() if line.startswith("control ")}
    assert rows["pbvs / oracle: success rate"].split()[-1] == "-"  # no paper figure: the paper reports hvsc-fuzzy
    hv = rows["hvsc-fuzzy / oracle: success rate"]
    assert "0.9625" in hv and ">= 0.96" in hv
    lo = c["hvsc-fuzzy"]["oracle"]["ci95"][0]
    assert hv.endswith("undecided" if lo < 0.96 <= c["hvsc-fuzzy"]["oracle"]["ci95"][1] else "MISSED")
    perfect = all(c[k]["oracle"]["success_rate"] == 1.0 for k in ("pbvs", "hvsc-fuzzy"))
    assert ("these trials are too easy to tell them apart" in " ".join(text.split())) == perfect
    assert "real photos: fruit box AP50 of cr-threshold on tomato-real-v1/test (139 photos)" in text
    frames = doc["real"]["cr-threshold"]["real"]["gallery_frames"]
    assert len(frames) == 3 and all(f'href="http://127.0.0.1:8765/#frame={i}"' in html for i in frames)
    assert "<code>tomatovision review tomato-real-v1</code>" in html


def test_an_existing_run_is_never_overwritten(run):
    root, path, doc, _ = run[:4]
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


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"), reason="Debian's chromium is not installed")
def test_a_gallery_image_enlarges_on_click(run):
    pw = pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.route("**/*", lambda route: route.abort() if not route.request.url.startswith(("file:", "data:"))
                       else route.continue_())  # nothing leaves the machine
            page.goto((run[1] / "index.html").as_uri())
            box, big = page.locator("#lightbox"), page.locator("#lightbox img")
            assert not box.is_visible()
            thumb = page.locator('#approach-gt .imgs img[alt="gallery_sweep-3d"]')
            thumb.scroll_into_view_if_needed()
            small = thumb.bounding_box()["width"]
            thumb.click()
            assert box.is_visible() and big.get_attribute("src") == thumb.get_attribute("src")
            shown = page.evaluate("""() => { const i = document.querySelector('#lightbox img');  // object-fit: contain
                return Math.min(i.clientWidth / i.naturalWidth, i.clientHeight / i.naturalHeight) * i.naturalWidth; }""")
            assert shown > 1.5 * small  # enlarged to the window (1280 px wide), from about 560 px
            big.click()  # its own size; Escape, the close button or a click beside it closes
            assert "full" in box.get_attribute("class") and big.bounding_box()["width"] == page.evaluate(
                "document.querySelector('#lightbox img').naturalWidth")
            page.keyboard.press("Escape")
            assert not box.is_visible()
            thumb.click()
            page.locator("#lightbox button").click()
            assert not box.is_visible()
            thumb.click()
            page.mouse.click(5, 5)
            assert not box.is_visible()
            link = page.locator('#approach-gt a[href^="http://127.0.0.1:8765/#frame="]').first
            assert link.is_visible() and re.fullmatch(r"1: frame \d+", link.inner_text())
        finally:
            browser.close()
