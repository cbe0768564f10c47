"""Labelling from predictions in ``tomatovision review``: accept, correct, reject, undo (API and headless Chromium)."""
from __future__ import annotations

import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the review page needs fastapi (pip install 'tomatovision[review]')")
pytest.importorskip("httpx", reason="FastAPI's TestClient needs httpx")

from click.testing import CliRunner  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient  # noqa: E402

from tomatovision.cli import main  # noqa: E402
from tomatovision.data import DatasetError, load  # noqa: E402
from tomatovision.instances import decode_mask, encode_mask  # noqa: E402
from tomatovision.review.app import create_app  # noqa: E402
from tomatovision.review.candidates import BadMask, mask_payload, parse_mask  # noqa: E402

from .browser import CHROMIUM, accept_current, browser_page, review_server  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:Using `httpx` with `starlette.testclient`")
BASE = "http://127.0.0.1:8765"
H, W = 480, 640


@pytest.fixture()
def ds(synth_dir, tmp_path) -> Path:
    """The synthetic frames with every annotation removed: an unlabelled RGB-D dataset (as `dataset import bag`
    writes one), saved compactly as the review store writes it."""
    dst = tmp_path / "ds"
    shutil.copytree(synth_dir, dst)
    doc = json.loads((dst / "annotations.json").read_text())
    doc["annotations"] = []
    (dst / "annotations.json").write_text(json.dumps(doc, separators=(",", ":")))
    return dst


@pytest.fixture()
def truth(synth_dir) -> dict:
    return json.loads((synth_dir / "annotations.json").read_text())


@pytest.fixture()
def preds(truth, tmp_path) -> Path:
    """The true fruit, peduncle and main-stem masks as predictions (fruit k of image i scores 0.9 - 0.01 k; image 2's
    fruits 0.2 lower)."""
    out = []
    for a in truth["annotations"]:
        if a["category_id"] in (1, 2, 3):
            k = sum(1 for r in out if r["image_id"] == a["image_id"] and r["category_id"] == a["category_id"])
            score = 0.9 - 0.01 * k - (0.2 if a["image_id"] == 2 and a["category_id"] == 1 else 0)
            out.append({"image_id": a["image_id"], "category_id": a["category_id"], "score": round(score, 3),
                        "segmentation": a["segmentation"]})
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(out))
    return p


def _client(ds, preds=None, **kw) -> TestClient:
    return TestClient(create_app(ds, predictions=preds, labeller="tester", **kw), base_url=BASE)


def _doc(ds: Path) -> dict:
    return json.loads((ds / "annotations.json").read_text())


def _true_fruits(truth, image_id):
    return [a for a in truth["annotations"] if a["image_id"] == image_id and a["category_id"] == 1]


def test_every_prediction_is_a_candidate_on_unlabelled_frames(ds, preds, truth):
    c = _client(ds, preds)
    frames = {f["image_id"]: f for f in c.get("/api/frames").json()["frames"]}
    for i in (1, 2):
        assert frames[i]["n_fruits"] == 0
        assert frames[i]["misses"] is None and frames[i]["false_positives"] is None  # no ground truth: no FPs
        assert len(frames[i]["candidate_scores"]) == len(_true_fruits(truth, i))
    d = c.get("/api/frames/1").json()
    assert d["false_positives_list"] == [] and d["fruits"] == []
    cands = d["candidates"]
    assert [x["status"] for x in cands] == ["candidate"] * len(_true_fruits(truth, 1))
    assert [x["score"] for x in cands] == sorted((x["score"] for x in cands), reverse=True)
    # the mask sent to the page decodes to the predicted mask
    best = next(a for a in _true_fruits(truth, 1))
    got = parse_mask(cands[0]["mask"], H, W)
    assert np.array_equal(got, decode_mask(best["segmentation"]))
    assert d["depth_range"][0] < d["depth_range"][1]
    # sort: lowest best score first (image 2's fruits score lower); the sort needs predictions
    assert [f["image_id"] for f in c.get("/api/frames", params={"sort": "score"}).json()["frames"]] == [2, 1]
    assert [f["image_id"] for f in c.get("/api/frames", params={"sort": "index"}).json()["frames"]] == [1, 2]
    r = _client(ds).get("/api/frames", params={"sort": "score"})
    assert r.status_code == 422 and "need predictions" in r.json()["detail"]
    # depth for the cursor readout: uint16 millimetres
    raw = np.frombuffer(c.get("/api/frames/1/depth.bin").content, "<u2").reshape(H, W)
    depth = load(ds)[0].frame.depth
    assert np.abs(raw[depth > 0] / 1000.0 - depth[depth > 0]).max() <= 0.0006
    assert c.get("/api/colourbar.png").headers["content-type"] == "image/png"


def test_accept_writes_a_fruit_annotation_with_estimated_3d(ds, preds, truth):
    orig = (ds / "annotations.json").read_bytes()
    c = _client(ds, preds)
    d = c.get("/api/frames/1").json()
    cand = d["candidates"][0]
    r = c.post(f"/api/frames/1/predictions/{cand['key']}/accept", json={"version": d["version"]})
    assert r.status_code == 200, r.text
    assert (ds / "annotations.json.bak").read_bytes() == orig
    anns = _doc(ds)["annotations"]
    assert len(anns) == 1
    a = anns[0]
    assert a["id"] == r.json()["ann_id"] == 1
    assert (a["image_id"], a["category_id"], a["iscrowd"], a["label_source"]) == (1, 1, 0, "prediction")
    assert a["prediction"]["score"] == cand["score"] and a["prediction"]["source"] == "preds.json"
    assert a["labeller"] == "tester" and a["time"].endswith("Z")
    true = _true_fruits(truth, 1)[0]
    assert np.array_equal(decode_mask(a["segmentation"]), decode_mask(true["segmentation"]))
    assert a["area"] == true["area"] and a["bbox"] == [float(b) for b in true["bbox"]]
    est = a["estimated_3d"]
    assert est["label_source"] == "estimated" and "fruit_3d" not in a
    assert set(est["reasons"]) == {"position", "pose", "approach"} and est["reasons"]["position"] is None
    assert np.linalg.norm(np.subtract(est["center_m"], true["fruit_3d"]["center"])) < 0.03  # cap-mean, on depth
    assert est["approach"] in ("left", "front", "right", "blocked")
    # the dataset reloads: the fruit is a labelled fruit, the prediction is no longer offered
    ds2 = load(ds)
    assert [x["id"] for x in ds2.anns[1]] == [1] and ds2.fruit_labels() == []  # no fruit_3d: not a geometry label
    d = c.get("/api/frames/1").json()
    assert [f["ann_id"] for f in d["fruits"]] == [1] and d["fruits"][0]["label_source"] == "prediction"
    assert d["fruits"][0]["estimated"]["approach"] == est["approach"]
    assert next(x for x in d["candidates"] if x["key"] == cand["key"])["status"] == "accepted"
    assert d["false_positives_list"] == [] and d["false_positives"] is None  # still candidates, not errors
    assert len([x for x in d["candidates"] if x["status"] == "candidate"]) == len(_true_fruits(truth, 1)) - 1
    again = c.post(f"/api/frames/1/predictions/{cand['key']}/accept", json={})
    assert again.status_code == 409 and "accepted already (annotation 1)" in again.json()["detail"]
    # label mode works on it; undo takes the label, then the fruit, back
    r = c.put("/api/frames/1/fruits/1/label", json={"approach": "left", "category": "II", "ripeness": "red"})
    assert r.status_code == 200
    assert _doc(ds)["annotations"][0]["human_label"]["approach"] == "left"
    assert c.post("/api/undo", json={}).json()["kind"] == "label"
    u = c.post("/api/undo", json={}).json()
    assert (u["kind"], u["ann_id"], u["key"]) == ("accept", 1, cand["key"])
    assert (ds / "annotations.json").read_bytes() == orig
    assert c.get("/api/frames/1").json()["candidates"][0]["status"] == "candidate"


def test_correct_then_accept(ds, preds):
    c = _client(ds, preds)
    cand = max(c.get("/api/frames/1").json()["candidates"], key=lambda x: x["area"])
    m = parse_mask(cand["mask"], H, W)
    ys, xs = np.nonzero(m)
    cut = m.copy()
    cut[:, int(np.median(xs)):] = False  # the person erases the right half
    r = c.post(f"/api/frames/1/predictions/{cand['key']}/accept", json={"mask": mask_payload_of(cut)})
    assert r.status_code == 200, r.text
    a = _doc(ds)["annotations"][0]
    assert a["label_source"] == "prediction-corrected"
    assert np.array_equal(decode_mask(a["segmentation"]), cut) and a["area"] == int(cut.sum()) < cand["area"]
    assert a["bbox"][0] + a["bbox"][2] <= np.median(xs) + 1
    # a compressed RLE string is taken too; the unchanged mask is "prediction", not corrected
    other = next(x for x in c.get("/api/frames/1").json()["candidates"] if x["status"] == "candidate")
    rle = encode_mask(parse_mask(other["mask"], H, W))
    r = c.post(f"/api/frames/1/predictions/{other['key']}/accept", json={"mask": rle})
    assert r.status_code == 200 and r.json()["annotation"]["label_source"] == "prediction"
    load(ds)


def mask_payload_of(m: np.ndarray) -> dict:
    from tomatovision.instances import Instance

    return mask_payload(Instance("fruit", encode_mask(m), (0, 0, 0, 0)))


def test_reject_is_recorded_and_undone(ds, preds):
    orig = (ds / "annotations.json").read_bytes()
    c = _client(ds, preds)
    k1, k2 = [x["key"] for x in c.get("/api/frames/1").json()["candidates"][:2]]
    r = c.post(f"/api/frames/1/predictions/{k1}/reject", json={})
    assert r.status_code == 200, r.text
    rej = _doc(ds)["info"]["review"]["rejected"]
    assert [(x["image_id"], x["key"], x["labeller"], x["source"]) for x in rej] == [(1, k1, "tester", "preds.json")]
    assert _doc(ds)["annotations"] == []
    st = {x["key"]: x["status"] for x in c.get("/api/frames/1").json()["candidates"]}
    assert st[k1] == "rejected"
    assert len(c.get("/api/frames/1").json()["candidate_scores"]) == len(st) - 1
    for verb in ("reject", "accept"):
        r = c.post(f"/api/frames/1/predictions/{k1}/{verb}", json={})
        assert r.status_code == 409 and "was rejected" in r.json()["detail"]
    # a new server reads the record: still not offered
    assert {x["key"]: x["status"] for x in _client(ds, preds).get("/api/frames/1").json()["candidates"]}[k1] == \
        "rejected"
    assert c.post(f"/api/frames/1/predictions/{k2}/accept", json={}).status_code == 200
    assert c.post("/api/undo", json={}).json()["kind"] == "accept"
    u = c.post("/api/undo", json={}).json()
    assert (u["kind"], u["key"]) == ("reject", k1)
    assert (ds / "annotations.json").read_bytes() == orig  # byte for byte: info.review made and removed again
    assert c.post("/api/undo", json={}).status_code == 400


def test_bad_requests_get_clear_4xx_and_write_nothing(ds, preds):
    orig = (ds / "annotations.json").read_bytes()
    c = _client(ds, preds)
    d1, d2 = c.get("/api/frames/1").json(), c.get("/api/frames/2").json()
    k = d1["candidates"][0]["key"]
    url = f"/api/frames/1/predictions/{k}/accept"

    def detail(r, code):
        assert r.status_code == code, r.text
        return r.json()["detail"]

    assert "no fruit prediction with key 'nosuch'" in detail(c.post("/api/frames/1/predictions/nosuch/accept",
                                                                    json={}), 404)
    other = d2["candidates"][0]["key"]  # a prediction of image 2 named on image 1
    assert "image 1 has no fruit prediction" in detail(c.post(f"/api/frames/1/predictions/{other}/accept",
                                                              json={}), 404)
    assert "no image with id 99" in detail(c.post(f"/api/frames/99/predictions/{k}/reject", json={}), 404)
    bad = {"size": [H, W + 1], "counts": [H * (W + 1)]}
    assert "mask.size" in detail(c.post(url, json={"mask": bad}), 422)
    assert "mask.counts" in detail(c.post(url, json={"mask": {"size": [H, W], "counts": [5, 6]}}), 422)
    assert "malformed RLE" in detail(c.post(url, json={"mask": {"size": [H, W], "counts": "!!x"}}), 422)
    assert "mask.counts" in detail(c.post(url, json={"mask": {"size": [H, W], "counts": [H * W - 1, True]}}), 422)
    assert "is empty" in detail(c.post(url, json={"mask": {"size": [H, W], "counts": [H * W]}}), 422)
    assert detail(c.post(url, json={"mask": [1, 2]}), 422)[0]["loc"] == ["body", "mask"]
    assert "must be an RLE" in detail(c.post(url, json={"mask": {"counts": [1]}}), 422)
    assert c.post(url, json={"colour": "red"}).status_code == 422
    assert "another page" in detail(c.post(url, json={"version": "0" * 64}), 409)
    assert "no predictions to accept" in detail(_client(ds).post(url, json={}), 422)
    assert (ds / "annotations.json").read_bytes() == orig and not (ds / "annotations.json.bak").exists()
    # another tool saved the file: refused, never overwritten
    doc = _doc(ds)
    doc["info"]["note"] = "edited elsewhere"
    (ds / "annotations.json").write_text(json.dumps(doc))
    assert "changed on disk" in detail(c.post(url, json={}), 409)
    assert "changed on disk" in detail(c.post(f"/api/frames/1/predictions/{k}/reject", json={}), 409)
    assert _doc(ds)["info"]["note"] == "edited elsewhere" and _doc(ds)["annotations"] == []
    with pytest.raises(BadMask, match="mask.size"):
        parse_mask({"size": [1, 1], "counts": [1]}, H, W)


def test_loader_validates_the_new_fields(ds, preds):
    c = _client(ds, preds)
    k = c.get("/api/frames/1").json()["candidates"][0]["key"]
    assert c.post(f"/api/frames/1/predictions/{k}/accept", json={}).status_code == 200
    good = _doc(ds)
    for field, value, msg in [("label_source", "guess", "must be one of"),
                              ("estimated_3d", [1, 2], "must be an object"), ("prediction", "x", "must be an object")]:
        doc = json.loads(json.dumps(good))
        doc["annotations"][0][field] = value
        (ds / "annotations.json").write_text(json.dumps(doc))
        with pytest.raises(DatasetError, match=msg) as e:
            load(ds)
        assert field in e.value.field and "annotations.json" in str(e.value.file)
    doc = json.loads(json.dumps(good))
    doc["annotations"][0]["estimated_3d"]["label_source"] = "measured"
    (ds / "annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="estimated_3d.label_source"):
        load(ds)
    doc = json.loads(json.dumps(good))
    doc["info"]["review"] = {"rejected": [{"key": 3}]}
    (ds / "annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="info.review.rejected"):
        create_app(ds, predictions=preds)


def test_model_runs_lazily_per_frame(synth_dir, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(synth_dir, ds)
    c = _client(ds, model="cr-threshold")
    assert c.get("/api/info").json()["predictions"]["model"] == "cr-threshold"
    assert [f["predicted"] for f in c.get("/api/frames").json()["frames"]] == [False, False]
    d = c.get("/api/frames/1").json()
    assert d["predicted"] is True
    cand = next(x for x in d["candidates"] if x["status"] == "candidate")  # a fruit the dataset's labels miss
    assert cand["iou"] < 0.5
    r = c.post(f"/api/frames/1/predictions/{cand['key']}/accept", json={})
    assert r.status_code == 200, r.text
    a = r.json()["annotation"]
    assert a["prediction"]["source"] == "cr-threshold"
    assert "no peduncle or main stem" in a["estimated_3d"]["reasons"]["approach"]  # the model predicts fruit only
    assert [f["predicted"] for f in c.get("/api/frames").json()["frames"]] == [True, False]


def test_match_by_file_name(ds, preds, tmp_path):
    recs = json.loads(preds.read_text())
    names = {r["id"]: r["file_name"] for r in _doc(ds)["images"]}
    by_name = tmp_path / "by_name.json"
    by_name.write_text(json.dumps([{**{k: v for k, v in r.items() if k != "image_id"},
                                    "file_name": names[r["image_id"]]} for r in recs]))
    c = _client(ds, by_name, match_by="file_name")
    assert len(c.get("/api/frames/1").json()["candidates"]) == len(_client(ds, preds).get(
        "/api/frames/1").json()["candidates"]) > 0
    with pytest.raises(DatasetError, match="file_name"):
        create_app(ds, predictions=by_name)  # the ids are missing: the error says to match by file name


def test_cli_usage_errors(ds, preds):
    run = CliRunner().invoke
    r = run(main, ["review", str(ds), "--predictions", str(preds), "--model", "cr-threshold"])
    assert r.exit_code == 2 and "not both" in r.output
    r = run(main, ["review", str(ds), "--weights", "x.pt"])
    assert r.exit_code == 2 and "--weights goes with --model" in r.output
    r = run(main, ["review", str(ds), "--match-by", "file_name"])
    assert r.exit_code == 2 and "use it with --predictions" in r.output
    r = run(main, ["review", str(ds), "--model", "no-such-model"])
    assert r.exit_code == 2 and "--model: unknown model 'no-such-model'" in r.output and "Traceback" not in r.output


def test_evaluate_detection_after_accepting(ds, preds, tmp_path):
    c = _client(ds, preds)
    for _ in range(2):
        k = next(x["key"] for x in c.get("/api/frames/1").json()["candidates"] if x["status"] == "candidate")
        assert c.post(f"/api/frames/1/predictions/{k}/accept", json={}).status_code == 200
    assert len(_doc(ds)["annotations"]) == 2
    out = tmp_path / "det"
    r = CliRunner().invoke(main, ["evaluate", "detection", "--data", str(ds), "--split", "all", "--predictions",
                                  str(preds), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "fruit      AP 1.000  AP50 1.000  (n_gt 2)" in r.output  # the two accepted fruits, found
    assert "tp 2," in r.output and "fn 0)" in r.output
    assert (out / "metrics.json").is_file()


# --- the page in a browser -----------------------------------------------------------------------------------

@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} (Debian package chromium)")
def test_label_from_predictions_in_browser(ds, preds, truth):
    pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")
    n1 = len(_true_fruits(truth, 1))
    with review_server(ds, predictions=preds) as url, browser_page() as page:
        page.goto(url + "/#frame=1")
        page.wait_for_selector("body[data-state=ready]")
        assert "no labelled fruit yet" in page.locator("#current").inner_text()
        assert page.locator("#cands tbody tr").count() == n1
        accepted = [accept_current(page), accept_current(page)]
        doc = _doc(ds)
        assert [a["id"] for a in doc["annotations"]] == accepted == [1, 2]
        assert all(a["label_source"] == "prediction" and a["estimated_3d"]["label_source"] == "estimated"
                   and "fruit_3d" not in a for a in doc["annotations"])
        assert page.locator("#fruits tbody tr").count() == 2 and page.locator("#cands tbody tr").count() == n1 - 2
        page.wait_for_function("/2\\/2|0\\/2/.test(document.querySelector('#frames li').textContent)")
        assert "fp" not in page.locator("#frames li").first.inner_text()  # candidates, not false positives
        # the score slider hides low scores, live
        page.locator("#thr").fill("0.95")
        assert page.locator("#cands tbody tr").count() == 0
        page.locator("#thr").fill("0")
        assert page.locator("#cands tbody tr").count() == n1 - 2
        # correct one with the brush: erase a stripe through the selected prediction, then save
        key = page.evaluate("visibleCands().reduce((a, b) => (b.area > a.area ? b : a)).key")  # the largest
        page.locator(f'#cands tbody tr[data-key="{key}"]').click()
        assert page.locator("#cands tbody tr.sel").get_attribute("data-key") == key
        cand = next(x for x in json.loads(page.evaluate("JSON.stringify(S.frame.candidates)")) if x["key"] == key)
        x, y, w, h = cand["bbox"]
        page.locator("#cands tbody tr.sel button.correct").click()
        page.click("#tool-erase")
        page.locator("#brush-radius").fill("6")
        box = page.locator("#rgb").bounding_box()
        sx, sy = box["width"] / W, box["height"] / H
        page.mouse.move(box["x"] + (x + w / 2) * sx, box["y"] + (y - 2) * sy)
        page.mouse.down()
        page.mouse.move(box["x"] + (x + w / 2) * sx, box["y"] + (y + h + 2) * sy, steps=12)
        page.mouse.up()
        shot = os.environ.get("TOMATOVISION_REVIEW_PREDICTIONS_SCREENSHOT")
        if shot:  # docs/images/review-predictions.png: a correction in progress beside the accepted fruits, zoomed
            page.mouse.move(box["x"] + (x + w / 2) * sx, box["y"] + (y + h / 2) * sy)
            page.mouse.wheel(0, -450)
            page.wait_for_timeout(300)
            _screenshot(page, Path(shot))
            page.click("#zoom-reset")
        page.click("#edit-save")
        page.wait_for_function("document.body.dataset.state === 'saved' && "
                               "/prediction-corrected/.test(document.querySelector('#status').textContent)")
        a = _doc(ds)["annotations"][-1]
        assert a["label_source"] == "prediction-corrected" and a["prediction"]["key"] == key
        assert 0 < a["area"] < cand["area"]
        # undo the correction (u), then reject one (x), which is recorded
        page.keyboard.press("u")
        page.wait_for_function("/undone: accept/.test(document.querySelector('#status').textContent)")
        assert len(_doc(ds)["annotations"]) == 2
        page.keyboard.press("x")
        page.wait_for_function("/rejected: prediction/.test(document.querySelector('#status').textContent)")
        assert len(_doc(ds)["info"]["review"]["rejected"]) == 1
        # depth under the cursor, in metres: the frame's depth at that pixel
        u, v = int(x + w / 2), int(y + h / 2)
        box = page.locator("#rgb").bounding_box()
        page.mouse.move(box["x"] + (u + 0.5) * sx, box["y"] + (v + 0.5) * sy)
        read = page.locator("#depth-read").inner_text()
        assert read == f"({u}, {v}): {load(ds)[0].frame.depth[v, u]:.3f} m", read
        # zoom (wheel) and pan (drag), then reset
        page.mouse.wheel(0, -400)
        assert page.locator("#zoom-val").inner_text() != "100%"
        before = page.locator("#rgb").bounding_box()
        page.mouse.down()
        page.mouse.move(box["x"] + (u + 0.5) * sx + 60, box["y"] + (v + 0.5) * sy + 30, steps=5)
        page.mouse.up()
        after = page.locator("#rgb").bounding_box()
        assert abs(after["x"] - before["x"] - 60) < 2 and abs(after["y"] - before["y"] - 30) < 2
        page.click("#zoom-reset")
        assert page.locator("#zoom-val").inner_text() == "100%"
        assert page.locator("#depth-near").inner_text().endswith(" m")
        # correct one with a polygon: add a square beside the predicted mask, close it (Enter), save (Enter)
        key = page.locator("#cands tbody tr").first.get_attribute("data-key")
        cand = next(x for x in json.loads(page.evaluate("JSON.stringify(S.frame.candidates)")) if x["key"] == key)
        page.locator("#cands tbody tr").first.click()
        page.keyboard.press("c")
        page.click("#tool-poly-add")
        box = page.locator("#rgb").bounding_box()
        for px, py in ((500, 400), (540, 400), (540, 440), (500, 440)):
            page.mouse.click(box["x"] + px * sx, box["y"] + py * sy)
        page.keyboard.press("Enter")  # closes the polygon
        page.keyboard.press("Enter")  # saves the fruit
        page.wait_for_function("document.body.dataset.state === 'saved' && "
                               "/prediction-corrected/.test(document.querySelector('#status').textContent)")
        a = _doc(ds)["annotations"][-1]
        m = decode_mask(a["segmentation"])
        assert a["prediction"]["key"] == key and m[405:435, 505:535].all() and a["area"] > cand["area"] + 1500
        # a report's link opens its frame
        page.goto(url + "/#frame=2")
        page.reload()
        page.wait_for_selector("body[data-state=ready]")
        assert page.locator("#title").inner_text().startswith("image 2 ")
        assert not page.errors, page.errors


def _screenshot(page, out: Path) -> None:
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(page.screenshot(full_page=False))).convert("RGB")
    im.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(out, optimize=True)
