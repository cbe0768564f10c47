"""tomatovision review: the API (TestClient) and the page in headless Chromium (Playwright)."""
from __future__ import annotations

import json
import os
import shutil
import socket
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the review page needs fastapi (pip install 'tomatovision[review]')")
pytest.importorskip("httpx", reason="FastAPI's TestClient needs httpx")

import warnings  # noqa: E402

from click.testing import CliRunner  # noqa: E402

with warnings.catch_warnings():  # starlette >= 1.x: "use httpx2"; httpx still works
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient  # noqa: E402

from tomatovision.cli import main  # noqa: E402
from tomatovision.data import load  # noqa: E402
from tomatovision.review.app import HostRefused, check_host, create_app, make_server  # noqa: E402
from tomatovision.review.store import HUMAN_KEY  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:Using `httpx` with `starlette.testclient`")
CHROMIUM = "/usr/bin/chromium"
BASE = "http://127.0.0.1:8765"  # the Host the app accepts (TestClient's default 'testserver' is refused)


@pytest.fixture()
def ds(synth_dir, tmp_path) -> Path:
    """A fresh copy per test (tests write annotations.json)."""
    dst = tmp_path / "ds"
    shutil.copytree(synth_dir, dst)
    return dst


def _doc(ds: Path) -> dict:
    return json.loads((ds / "annotations.json").read_text())


def _fruits(doc: dict, image_id: int) -> list[dict]:
    return [a for a in doc["annotations"] if a["image_id"] == image_id and a["category_id"] == 1]


@pytest.fixture()
def preds(ds, tmp_path) -> Path:
    """Image 1: every fruit but the first predicted (one miss) and a leaf predicted as a fruit (one false
    positive); image 2: every fruit."""
    doc = _doc(ds)
    out = []
    for img in (1, 2):
        for k, a in enumerate(_fruits(doc, img)):
            if img == 1 and k == 0:
                continue
            out.append({"image_id": img, "category_id": 1, "score": 0.9, "segmentation": a["segmentation"]})
    leaf = max((a for a in doc["annotations"] if a["image_id"] == 1 and a["category_id"] == 5),
               key=lambda a: a["area"])
    out.append({"image_id": 1, "category_id": 1, "score": 0.8, "segmentation": leaf["segmentation"]})
    p = tmp_path / "predictions.json"
    p.write_text(json.dumps(out))
    return p


def _client(ds, preds=None, **kw) -> TestClient:
    return TestClient(create_app(ds, predictions=preds, labeller="tester", **kw), base_url=BASE)


def test_frame_list_and_filters(ds, preds):
    c = _client(ds)
    r = c.get("/api/frames")
    assert r.status_code == 200
    frames = r.json()["frames"]
    assert [f["image_id"] for f in frames] == [1, 2]
    doc = _doc(ds)
    assert frames[0]["n_fruits"] == len(_fruits(doc, 1)) and frames[0]["n_labelled"] == 0
    split1 = frames[0]["split"]
    assert all(f["split"] == split1 for f in c.get("/api/frames", params={"split": split1}).json()["frames"])
    assert c.get("/api/frames", params={"split": "nosuch"}).json()["frames"] == []
    assert len(c.get("/api/frames", params={"class": "fruit"}).json()["frames"]) == 2
    # image 1 has only red fruits, image 2 green and orange ones
    assert [f["image_id"] for f in c.get("/api/frames", params={"ripeness": "green"}).json()["frames"]] == [2]
    assert c.get("/api/frames", params={"error": "misses"}).status_code == 422  # no predictions loaded
    assert c.get("/").status_code == 200 and "tomatovision review" in c.get("/").text
    assert c.get("/static/app.js").status_code == 200

    cp = _client(ds, preds)
    by_id = {f["image_id"]: f for f in cp.get("/api/frames").json()["frames"]}
    assert (by_id[1]["misses"], by_id[1]["false_positives"]) == (1, 1)
    assert (by_id[2]["misses"], by_id[2]["false_positives"]) == (0, 0)
    for err in ("misses", "false_positives", "any"):
        assert [f["image_id"] for f in cp.get("/api/frames", params={"error": err}).json()["frames"]] == [1]
    assert cp.get("/api/frames", params={"error": "bogus"}).status_code == 422


def test_frame_view_and_pngs(ds, preds):
    c = _client(ds, preds)
    d = c.get("/api/frames/1").json()
    assert d["width"] == 640 and d["height"] == 480 and d["has_depth"]
    status = [f["match"]["status"] for f in d["fruits"]]
    assert status.count("missed") == 1 and status.count("matched") == len(status) - 1
    assert len(d["false_positives_list"]) == 1 and d["false_positives_list"][0]["class"] == "fruit"
    assert all(f["geometry"]["approach"] in ("left", "front", "right", "blocked") for f in d["fruits"])
    imgs = {}
    for layer in ("gt", "pred", "plain"):
        r = c.get("/api/frames/1/image.png", params={"layer": layer})
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        imgs[layer] = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert imgs[layer].shape == (480, 640, 3)
    assert not np.array_equal(imgs["gt"], imgs["plain"]) and not np.array_equal(imgs["pred"], imgs["plain"])
    # the miss is drawn magenta, the false positive amber (BGR here)
    assert ((imgs["pred"] == (255, 0, 255)).all(-1)).any() and ((imgs["pred"] == (0, 170, 255)).all(-1)).any()
    r = c.get("/api/frames/1/depth.png")
    assert r.status_code == 200
    assert cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR).shape == (480, 640, 3)
    assert c.get("/api/frames/99").status_code == 404
    assert c.get("/api/frames/99/image.png").status_code == 404
    assert c.get("/api/frames/x").status_code == 422
    assert c.get("/api/frames/1/image.png", params={"layer": "nope"}).status_code == 422
    assert _client(ds).get("/api/frames/1/image.png", params={"layer": "pred"}).status_code == 422
    # clicking: the pixel at a fruit's mask centre selects that fruit
    f = d["fruits"][0]
    from tomatovision.instances import decode_mask

    ann = next(a for a in load(ds).anns[1] if a["id"] == f["ann_id"])
    ys, xs = np.nonzero(decode_mask(ann["_rle"]))
    k = len(xs) // 2
    assert c.get("/api/frames/1/at", params={"x": xs[k] + 0.5, "y": ys[k] + 0.5}).json()["ann_id"] == f["ann_id"]
    assert c.get("/api/frames/1/at", params={"x": 5000, "y": 5}).json()["ann_id"] is None


def test_label_write_undo_and_backup(ds):
    orig = (ds / "annotations.json").read_bytes()
    c = _client(ds)
    fruits = c.get("/api/frames/1").json()["fruits"]
    a1, a2 = fruits[0]["ann_id"], fruits[1]["ann_id"]
    assert not (ds / "annotations.json.bak").exists()
    r = c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "left"})
    assert r.status_code == 200, r.text
    lab = r.json()["human_label"]
    assert lab["approach"] == "left" and lab["category"] is None and lab["ripeness"] is None
    assert lab["source"] == "human" and lab["labeller"] == "tester" and lab["time"].endswith("Z")
    assert (ds / "annotations.json.bak").read_bytes() == orig  # the backup: the file before the first write
    v1 = r.json()["version"]
    r = c.put(f"/api/frames/1/fruits/{a1}/label", json={"category": "II", "ripeness": "orange", "version": v1})
    assert r.status_code == 200 and r.json()["human_label"]["approach"] == "left"
    c.put(f"/api/frames/1/fruits/{a2}/label", json={"approach": "blocked"})
    assert (ds / "annotations.json.bak").read_bytes() == orig  # made once per session
    doc, before = _doc(ds), json.loads(orig)
    on_disk = {a["id"]: a for a in doc["annotations"]}
    assert {k: on_disk[a1][HUMAN_KEY][k] for k in ("approach", "category", "ripeness")} == \
        {"approach": "left", "category": "II", "ripeness": "orange"}
    for a, b in zip(doc["annotations"], before["annotations"]):  # nothing else moved: fruit_3d, attributes
        assert {k: v for k, v in a.items() if k != HUMAN_KEY} == b
    assert not list(ds.glob(".annotations.json.*"))  # no temporary file left
    shutil.copy(ds / "annotations.json.bak", ds / "before.json")
    loaded = load(ds)  # the loader reads the labelled file and ignores human_label
    assert [lab.to_dict() for _, lab in loaded.fruit_labels()] == \
        [lab.to_dict() for _, lab in load(ds / "before.json").fruit_labels()]
    assert c.get("/api/frames").json()["frames"][0]["n_labelled"] == 1  # a1 has all three fields
    assert c.get("/api/frames", params={"ripeness": "orange"}).json()["frames"][0]["image_id"] == 1

    r = c.post("/api/undo", json={})
    assert r.status_code == 200 and r.json()["ann_id"] == a2 and r.json()["human_label"] is None
    assert HUMAN_KEY not in {a["id"]: a for a in _doc(ds)["annotations"]}[a2]
    r = c.post("/api/undo", json={})
    assert r.json()["human_label"]["approach"] == "left" and r.json()["human_label"]["category"] is None
    assert {a["id"]: a for a in _doc(ds)["annotations"]}[a1][HUMAN_KEY]["category"] is None
    assert c.post("/api/undo", json={}).status_code == 200
    assert (ds / "annotations.json").read_bytes() == orig  # all undone: the original file, byte for byte
    assert c.post("/api/undo", json={}).status_code == 400  # nothing left
    assert c.get("/api/frames/1").json()["fruits"][0]["human"] is None


def test_label_on_fruit_without_3d_label(ds):
    doc = _doc(ds)
    a = _fruits(doc, 2)[0]
    del a["fruit_3d"]
    (ds / "annotations.json").write_text(json.dumps(doc))
    c = _client(ds)
    f = next(f for f in c.get("/api/frames/2").json()["fruits"] if f["ann_id"] == a["id"])
    assert f["geometry"] is None
    r = c.put(f"/api/frames/2/fruits/{a['id']}/label", json={"approach": "front", "category": "I", "ripeness": "red"})
    assert r.status_code == 200
    got = {x["id"]: x for x in _doc(ds)["annotations"]}[a["id"]]
    assert "fruit_3d" not in got and got[HUMAN_KEY]["source"] == "human"
    load(ds)  # still a valid dataset


def test_concurrent_change_is_refused(ds):
    c = _client(ds)
    a1 = c.get("/api/frames/1").json()["fruits"][0]["ann_id"]
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "right"}).status_code == 200
    # another tool saves the file
    doc = _doc(ds)
    doc["info"]["note"] = "edited elsewhere"
    (ds / "annotations.json").write_text(json.dumps(doc))
    edited = (ds / "annotations.json").read_bytes()
    r = c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "left"})
    assert r.status_code == 409 and "changed on disk" in r.json()["detail"]
    assert c.post("/api/undo", json={}).status_code == 409
    assert (ds / "annotations.json").read_bytes() == edited  # never overwritten
    # the page reloads: the server reads the file again; writes work again (the undo stack is gone)
    info = c.post("/api/reload", json={}).json()
    assert info["undo_depth"] == 0
    r = c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "left", "version": info["version"]})
    assert r.status_code == 200
    assert _doc(ds)["info"]["note"] == "edited elsewhere"
    # a file no longer valid on disk: the reload says so and the server keeps what it has
    good = (ds / "annotations.json").read_bytes()
    (ds / "annotations.json").write_text("{not json")
    r = c.post("/api/reload", json={})
    assert r.status_code == 422 and "no longer valid" in r.json()["detail"]
    (ds / "annotations.json").write_bytes(good)
    # a second tab that loaded an older version of the file is refused, too
    r = c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "front", "version": info["version"]})
    assert r.status_code == 409 and "another page" in r.json()["detail"]
    # a second review server on the same folder: its write makes the first one's next write stale
    c2 = _client(ds)
    assert c2.put(f"/api/frames/1/fruits/{a1}/label", json={"ripeness": "green"}).status_code == 200
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "front"}).status_code == 409
    assert {a["id"]: a for a in _doc(ds)["annotations"]}[a1][HUMAN_KEY]["approach"] == "left"


def test_bad_fruit_ids_and_values(ds):
    c = _client(ds)
    doc = _doc(ds)
    a1 = _fruits(doc, 1)[0]["id"]
    ped = next(a["id"] for a in doc["annotations"] if a["image_id"] == 1 and a["category_id"] == 2)
    other = _fruits(doc, 2)[0]["id"]
    assert c.put("/api/frames/1/fruits/999999/label", json={"approach": "left"}).status_code == 404
    assert c.put(f"/api/frames/1/fruits/{ped}/label", json={"approach": "left"}).status_code == 404  # not a fruit
    assert c.put(f"/api/frames/1/fruits/{other}/label", json={"approach": "left"}).status_code == 404  # other image
    assert c.put(f"/api/frames/99/fruits/{a1}/label", json={"approach": "left"}).status_code == 404
    assert c.put("/api/frames/1/fruits/abc/label", json={"approach": "left"}).status_code == 422
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={"approach": "up"}).status_code == 422
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={"category": "IV"}).status_code == 422
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={"colour": "red"}).status_code == 422
    assert c.put(f"/api/frames/1/fruits/{a1}/label", json={}).status_code == 422
    assert not (ds / "annotations.json.bak").exists()  # nothing was written


def test_local_only(ds):
    with pytest.raises(HostRefused):
        check_host("0.0.0.0")
    assert check_host("localhost") == "127.0.0.1"
    app = create_app(ds)
    for host in ("0.0.0.0", "192.168.1.5", "::", "example.org"):
        with pytest.raises(HostRefused):
            make_server(app, 8765, host)
    assert make_server(app, 8765).config.host == "127.0.0.1"
    r = CliRunner().invoke(main, ["review", str(ds), "--host", "0.0.0.0"])
    assert r.exit_code == 2 and "127.0.0.1 only" in r.output
    # DNS rebinding and cross-site writes
    c = TestClient(app, base_url="http://evil.example:8765")
    assert c.get("/api/frames").status_code == 403
    c = TestClient(app, base_url=BASE)
    a1 = c.get("/api/frames/1").json()["fruits"][0]["ann_id"]
    url = f"/api/frames/1/fruits/{a1}/label"
    assert c.put(url, json={"approach": "left"}, headers={"Origin": "http://evil.example"}).status_code == 403
    assert c.put(url, content='{"approach": "left"}', headers={"Content-Type": "text/plain"}).status_code == 415
    assert c.put(url, json={"approach": "left"}, headers={"Origin": BASE}).status_code == 200


def test_cli_says_how_to_install(ds, monkeypatch):
    monkeypatch.setitem(sys.modules, "fastapi", None)  # import fastapi raises ImportError
    r = CliRunner().invoke(main, ["review", str(ds)])
    assert r.exit_code == 1 and "pip install 'tomatovision[review]'" in r.output


# --- the page in a browser -----------------------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def server(ds, preds):
    port = _free_port()
    srv = make_server(create_app(ds, predictions=preds, labeller="tester"), port)
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    t0 = time.monotonic()
    while not srv.started:
        assert time.monotonic() - t0 < 20 and th.is_alive(), "review server did not start"
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(10)


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} (Debian package chromium)")
def test_label_in_browser(server, ds):
    pw = pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")
    doc = _doc(ds)
    first = sorted(_fruits(doc, 1), key=lambda a: (a["bbox"][0] + a["bbox"][2] / 2, a["bbox"][1], a["id"]))[0]
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server + "/")
            page.wait_for_selector("body[data-state=ready]")
            assert page.locator("#frames li").count() == 2
            page.keyboard.press("m")  # label mode: the first fruit is selected
            assert page.locator("#mode-label.on").count() == 1
            row = page.locator(f'#fruits tr[data-ann="{first["id"]}"]')
            assert "sel" in row.get_attribute("class")
            for key in ("l", "2", "g"):
                page.keyboard.press(key)
            page.wait_for_function("document.body.dataset.state === 'saved'")
            assert row.locator("td.h-approach").inner_text() == "left"
            page.keyboard.press("n")  # the next fruit: blocked, then undone
            page.keyboard.press("b")
            page.wait_for_function("document.body.dataset.state === 'saved'")
            page.keyboard.press("u")
            page.wait_for_function("document.body.dataset.state === 'saved' && /undone/.test("
                                   "document.querySelector('#status').textContent)")
            page.reload()
            page.wait_for_selector("body[data-state=ready]")
            row = page.locator(f'#fruits tr[data-ann="{first["id"]}"]')
            assert (row.locator("td.h-approach").inner_text(), row.locator("td.h-category").inner_text(),
                    row.locator("td.h-ripeness").inner_text()) == ("left", "II", "green")
            assert page.locator("td.h-approach", has_text="blocked").count() == 0
            assert page.locator("#mode-label.on").count() == 1  # the mode survives the reload (URL hash)
            on_disk = {a["id"]: a for a in _doc(ds)["annotations"]}
            lab = on_disk[first["id"]][HUMAN_KEY]
            assert (lab["approach"], lab["category"], lab["ripeness"], lab["source"]) == \
                ("left", "II", "green", "human")
            assert sum(HUMAN_KEY in a for a in on_disk.values()) == 1
            # another tool saves the file: the next key press is refused and the page says so
            (ds / "annotations.json").write_text(json.dumps(_doc(ds)))
            page.keyboard.press("f")
            page.wait_for_selector("#banner:not([hidden])")
            assert "changed on disk" in page.locator("#banner-text").inner_text()
            page.click("#reload")
            page.wait_for_selector("#banner", state="hidden")
            # a click on a fruit selects it; label it with the keys, as a person would
            big = max(_fruits(doc, 1), key=lambda a: a["area"])
            from tomatovision.instances import decode_mask

            ys, xs = np.nonzero(decode_mask({**big["segmentation"]}))
            k = len(xs) // 2
            box = page.locator("#rgb").bounding_box()
            page.mouse.click(box["x"] + (xs[k] + 0.5) * box["width"] / 640,
                             box["y"] + (ys[k] + 0.5) * box["height"] / 480)
            page.wait_for_selector(f'#fruits tr.sel[data-ann="{big["id"]}"]')
            for key in ("f", "3", "e"):
                page.keyboard.press(key)
            page.wait_for_function("document.body.dataset.state === 'saved'")
            lab = {a["id"]: a for a in _doc(ds)["annotations"]}[big["id"]][HUMAN_KEY]
            assert (lab["approach"], lab["category"], lab["ripeness"]) == ("front", "III", "red")
            shot = os.environ.get("TOMATOVISION_REVIEW_SCREENSHOT")
            if shot:  # docs/images/review.png: the predictions overlay, labels drawn
                page.select_option("#layer", "pred")
                page.wait_for_function("document.querySelector('#rgb').complete")
                page.wait_for_timeout(300)
                _screenshot(page, Path(shot))
            assert not errors, errors
        finally:
            browser.close()


def _screenshot(page, out: Path) -> None:
    """A palette PNG (< 300 KB) of the page."""
    import io

    from PIL import Image

    raw = page.screenshot(full_page=False)
    if os.environ.get("TOMATOVISION_REVIEW_SCREENSHOT_RAW"):
        Path(os.environ["TOMATOVISION_REVIEW_SCREENSHOT_RAW"]).write_bytes(raw)
    im = Image.open(io.BytesIO(raw)).convert("RGB")
    im.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(out, optimize=True)


@pytest.mark.parametrize("query, field", [
    ("x=nan&y=10", "x"), ("x=inf&y=10", "x"), ("x=-inf&y=10", "x"), ("x=1e400&y=10", "x"), ("x=10&y=nan", "y"),
    ("x=10&y=1e9", "y"), ("x=abc&y=10", "x"), ("y=10", "x"),
])
def test_pixel_query_rejects_non_finite_coordinates_with_422(ds, query, field):
    """The review API's parameters: a 422 naming the field, never an HTTP 500 (issue 22); the file is untouched."""
    before = (ds / "annotations.json").read_bytes()
    r = _client(ds).get(f"/api/frames/1/at?{query}")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["query", field]
    assert (ds / "annotations.json").read_bytes() == before
    assert _client(ds).get("/api/frames/1/at?x=10&y=10").status_code == 200
