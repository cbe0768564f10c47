"""The review web app (FastAPI): browse a dataset's frames, see predictions against the ground truth, label fruits.

``create_app(dataset_path, predictions=None)`` builds it; ``serve(app, port=8765)`` runs it with uvicorn on
127.0.0.1 (any other host is refused: the page writes annotations.json and has no log-in). Every request must
name 127.0.0.1 or localhost as its Host (a web page elsewhere cannot reach the server through DNS rebinding);
writes must be JSON from the page's own origin (a form on another site cannot post to it). See docs/review.md.
"""
from __future__ import annotations

import socket
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from fastapi import Body, FastAPI, HTTPException, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict

from ..data import DatasetError, load
from ..estimators.fruit import dataset_settings
from ..instances import decode_mask
from ..labels import APPROACH_LABELS, CATEGORIES
from . import candidates as cd
from . import frames as fr
from .store import FIELDS, HUMAN_KEY, RIPENESS, LabelStore, NothingToUndo, NotFound, StaleFile, now_iso

STATIC = Path(__file__).with_name("static")
LOCAL_HOSTS = ("127.0.0.1", "localhost")
DEFAULT_PORT = 8765
ERROR_FILTERS = ("any", "misses", "false_positives")
SORTS = ("index", "score", "iou")


class HostRefused(ValueError):
    """A host other than 127.0.0.1 / localhost was asked for."""


class LabelIn(BaseModel):
    """Fields to set (a field left out is kept; null clears it) and the version of the file the page saw."""

    model_config = ConfigDict(extra="forbid")
    approach: Optional[Literal[APPROACH_LABELS]] = None  # type: ignore[valid-type]
    category: Optional[Literal[CATEGORIES]] = None  # type: ignore[valid-type]
    ripeness: Optional[Literal[RIPENESS]] = None  # type: ignore[valid-type]
    version: Optional[str] = None


class UndoIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    version: Optional[str] = None


class AcceptIn(BaseModel):
    """Accept a prediction as a fruit: as it is, or with the person's corrected ``mask`` (an RLE)."""

    model_config = ConfigDict(extra="forbid")
    mask: Optional[dict] = None
    version: Optional[str] = None


class Review:
    """The state behind the app: the validated dataset, the label store, the predictions (a file or a model run
    lazily) with their matches and label candidates, a small sample cache."""

    def __init__(self, dataset_path, predictions=None, classes=None, score_threshold=None, labeller=None,
                 model=None, weights=None, match_by=None):
        self.dataset_path = dataset_path
        self._cache: OrderedDict = OrderedDict()
        self._cache_lock = threading.Lock()
        ds = load(dataset_path)
        self.fruit_cats = {k for k, v in ds.cat_names.items() if v == "fruit"}
        self.store = LabelStore(ds.annotations_path, self.fruit_cats, labeller)  # the raw file: writes go there
        self.source = _source(ds, predictions, classes, score_threshold, model, weights, match_by)
        self._matches: dict[int, fr.FrameMatch] = {}
        self._cands: dict[int, list[dict]] = {}
        self.set_dataset(ds)

    def set_dataset(self, ds, changed: set[int] | None = None) -> None:
        """Index a (re)loaded dataset; the matches and candidates of the ``changed`` frames (None: all) are
        computed again when next asked for."""
        self.ds, self.by_image = ds, {r["id"]: r for r in ds.images}
        self.order = [r["id"] for r in ds.images]
        self.index = {i: k for k, i in enumerate(self.order)}
        self.ann_by_id = {a["id"]: a for lst in ds.anns.values() for a in lst}
        self.fruit_cats = {k for k, v in ds.cat_names.items() if v == "fruit"}
        self.store.fruit_category_ids = set(self.fruit_cats)
        for d in (self._matches, self._cands):
            for i in (list(d) if changed is None else changed):
                d.pop(i, None)
        with self._cache_lock:
            for i in (list(self._cache) if changed is None else changed):
                self._cache.pop(i, None)

    def reload(self) -> None:
        """Read the dataset and annotations.json again (DatasetError when it is no longer valid; nothing changes)."""
        ds = load(self.dataset_path)
        self.store.reload()
        self.set_dataset(ds)

    def after_write(self, image_id: int) -> None:
        """The dataset again after this server added or removed an annotation of one frame."""
        self.set_dataset(load(self.dataset_path, check_images=False), {image_id})

    def anns(self, image_id: int) -> list[dict]:
        return self.ds.anns.get(image_id, [])

    def fruits(self, image_id: int) -> list[dict]:
        fruits = [a for a in self.anns(image_id) if a["category_id"] in self.fruit_cats]
        return sorted(fruits, key=lambda a: (a["bbox"][0] + a["bbox"][2] / 2, a["bbox"][1], a["id"]))

    def sample(self, image_id: int):
        with self._cache_lock:
            if image_id in self._cache:
                self._cache.move_to_end(image_id)
                return self._cache[image_id]
        s = self.ds.sample(self.by_image[image_id])
        with self._cache_lock:
            self._cache[image_id] = s
            while len(self._cache) > 6:
                self._cache.popitem(last=False)
        return s

    def rec(self, image_id: int) -> dict:
        if image_id not in self.by_image:
            raise HTTPException(404, f"no image with id {image_id}")
        return self.by_image[image_id]

    # --- predictions --------------------------------------------------------------------------------------
    def instances(self, image_id: int):
        """Every prediction of a frame (a model runs on it the first time)."""
        rec = self.by_image[image_id]
        return self.source.instances(image_id, rec, self.ds.intrinsics(rec), lambda: self.sample(image_id))

    def ready(self, image_id: int) -> bool:
        return self.source is not None and self.source.has(image_id)

    def match(self, image_id: int) -> fr.FrameMatch | None:
        """Predictions (at the threshold) against the frame's ground truth; None without predictions."""
        if self.source is None:
            return None
        if image_id not in self._matches:
            self._matches[image_id] = fr.match_frame(self.anns(image_id), self.ds.cat_names, self.instances(image_id),
                                                     self.source.classes, self.source.score_threshold)
        return self._matches[image_id]

    def candidates(self, image_id: int) -> list[dict]:
        """The frame's fruit predictions and their status (tomatovision.review.candidates)."""
        if self.source is None:
            return []
        if image_id not in self._cands:
            gt = [a for a in self.anns(image_id) if a["category_id"] in self.fruit_cats]
            self._cands[image_id] = cd.candidates(
                image_id, self.instances(image_id), [fr.gt_instance(a, self.ds.cat_names) for a in gt],
                [a["id"] for a in gt], self.store.accepted_keys(image_id), self.store.rejected_keys(image_id))
        return self._cands[image_id]

    def unlabelled(self, image_id: int) -> bool:
        """No ground truth but what was accepted from predictions: the predictions are candidates there, not
        false positives (and no misses are counted)."""
        return all(a.get("label_source") in ("prediction", "prediction-corrected") for a in self.anns(image_id))

    def fruit_category(self) -> int:
        if not self.fruit_cats:
            raise HTTPException(422, f"{self.store.path} has no 'fruit' category: an accepted prediction has no "
                                     "category to go to")
        return min(self.fruit_cats)

    # --- json views ---------------------------------------------------------------------------------------
    @staticmethod
    def ripeness_of(a: dict) -> str | None:
        return (a.get("attributes") or {}).get("ripeness") or (a.get("fruit_3d") or {}).get("ripeness")

    def frame_summary(self, image_id: int) -> dict:
        rec = self.by_image[image_id]
        fruits = self.fruits(image_id)
        labels = [self.store.label(a["id"]) for a in fruits]
        ready = self.ready(image_id)
        m = self.match(image_id) if ready else None
        unlabelled = self.unlabelled(image_id)
        cands = self.candidates(image_id) if ready else []
        rip = {self.ripeness_of(a) for a in fruits} | {(h or {}).get("ripeness") for h in labels}
        ious = None if m is None or not fruits else \
            [m.matched[a["id"]][1] if a["id"] in m.matched else 0.0 for a in fruits]
        return {"image_id": image_id, "index": self.index[image_id], "file_name": rec["file_name"],
                "split": rec.get("split"), "n_fruits": len(fruits),
                "n_labelled": sum(1 for h in labels if h and all(h.get(k) for k in FIELDS)),
                "classes": sorted({self.ds.cat_names[a["category_id"]] for a in self.anns(image_id)}),
                "ripeness": sorted(r for r in rip if r),
                "misses": None if m is None or unlabelled else len(m.missed),
                "false_positives": None if m is None or unlabelled else len(m.false_positives),
                "predicted": ready, "candidate_scores": [c["score"] for c in cands if c["status"] == "candidate"],
                "best_score": max((c["score"] for c in cands), default=None),
                "min_iou": None if not ious else round(min(ious), 3)}

    def frame_detail(self, image_id: int) -> dict:
        rec = self.rec(image_id)
        m = self.match(image_id)
        out = []
        for a in self.fruits(image_id):
            geo, est = a.get("fruit_3d"), a.get("estimated_3d")
            match = None
            if m is not None:
                if a["id"] in m.matched:
                    _, iou, score = m.matched[a["id"]]
                    match = {"status": "matched", "iou": round(iou, 3), "score": round(score, 3)}
                elif a["id"] in m.missed:
                    match = {"status": "missed"}
            out.append({
                "ann_id": a["id"], "fruit_id": a.get("fruit_id"), "bbox": [float(b) for b in a["bbox"]],
                "area": a.get("area"), "ripeness": self.ripeness_of(a), "label_source": a.get("label_source"),
                "geometry": None if geo is None else {
                    "approach": geo.get("approach"), "category": geo.get("category"),
                    "visible_fraction": geo.get("visible_fraction"), "distance_m": geo.get("distance_m"),
                    "fruit_type": geo.get("fruit_type")},
                "estimated": None if est is None else {
                    "approach": est.get("approach"), "center_m": est.get("center_m"), "phi_deg": est.get("phi_deg"),
                    "theta_deg": est.get("theta_deg"), "reasons": est.get("reasons")},
                "human": self.store.label(a["id"]), "match": match})
        unlabelled = self.unlabelled(image_id)
        fps = []
        if m is not None and not unlabelled:
            fps = [{"class": m.predictions[i].class_name, "score": round(float(m.predictions[i].score), 3),
                    "bbox": [round(float(b), 1) for b in m.predictions[i].bbox]} for i in m.false_positives]
        cands = [{k: v for k, v in c.items() if k != "_inst"}
                 | ({"mask": cd.mask_payload(c["_inst"])} if c["status"] == "candidate" else {})
                 for c in self.candidates(image_id)]
        s = self.sample(image_id)
        return {**self.frame_summary(image_id), "width": rec["width"], "height": rec["height"],
                "has_depth": "depth_file" in rec, "depth_range": fr.depth_range(s), "fruits": out,
                "false_positives_list": fps, "candidates": cands,
                "missed_other": [] if m is None or unlabelled else [  # missed instances of other classes than fruit
                    {"ann_id": g, "class": self.ds.cat_names[self.ann_by_id[g]["category_id"]],
                     "bbox": [float(b) for b in self.ann_by_id[g]["bbox"]]}
                    for g in m.missed if self.ann_by_id[g]["category_id"] not in self.fruit_cats],
                "version": self.store.sha256}

    def info(self) -> dict:
        splits = sorted({str(r.get("split")) for r in self.ds.images if r.get("split") is not None})
        rip = sorted({r for i in self.order for a in self.fruits(i) if (r := self.ripeness_of(a))})
        return {"dataset": str(self.ds.root), "name": self.ds.doc.get("info", {}).get("card") or self.ds.root.name,
                "n_images": len(self.order), "splits": splits,
                "classes": sorted(set(self.ds.cat_names.values())), "ripeness": sorted(set(rip) | set(RIPENESS)),
                "fields": {k: list(v) for k, v in FIELDS.items()},
                "predictions": None if self.source is None else self.source.describe(),
                "labeller": self.store.labeller, "writable": self.store.writable,
                "annotations": str(self.store.path), "backup": str(self.store.backup_path),
                "version": self.store.sha256, "undo_depth": len(self.store.undo_stack)}


def _source(ds, predictions, classes, score_threshold, model, weights, match_by):
    """The PredictionSource of ``--predictions FILE`` or ``--model NAME`` (ValueError / DatasetError on bad input)."""
    from ..models.predictions import PredictionsFile, parse_classes

    if predictions is not None and model is not None:
        raise ValueError("give --predictions FILE.json or --model NAME, not both")
    if weights is not None and model is None:
        raise ValueError("--weights goes with --model NAME")
    if match_by is not None and predictions is None:
        raise ValueError("--match-by says how a predictions file names images: use it with --predictions")
    if predictions is not None:
        cmap = parse_classes(classes) if isinstance(classes, str) else classes
        pf = PredictionsFile(predictions, ds.cat_names, cmap, score_threshold, match_by=match_by or "id")
        pf.check_against(ds)
        return cd.PredictionSource(predictions_file=pf)
    if model is not None:
        from ..engine.frames import MasksUnavailable, load_model

        try:
            m = load_model(model, weights, classes)
        except MasksUnavailable as e:
            raise ValueError(str(e).replace("--masks", "--model")) from None
        if score_threshold is not None:
            m.score_threshold = float(score_threshold)
        return cd.PredictionSource(model=m, model_name=model)
    return None


def _hostname(header: str) -> str:
    """The host of a Host header (``127.0.0.1:8765`` -> ``127.0.0.1``, ``[::1]:80`` -> ``[::1]``)."""
    if header.startswith("["):
        return header.split("]", 1)[0] + "]"
    return header.rsplit(":", 1)[0]


def create_app(dataset_path, predictions=None, classes=None, score_threshold=None, labeller=None,
               allowed_hosts=LOCAL_HOSTS, model=None, weights=None, match_by=None) -> FastAPI:
    """The review app of a dataset folder (or built card), optionally with a COCO results file or a zoo model
    (run lazily per frame) whose predictions are reviewed and can be accepted as fruit labels.

    classes: the predictions file's category map (``"1=fruit,2=peduncle"`` or a dict, as ``--classes``; with
    ``model``: its class map); score_threshold: the operating threshold (default 0.5); labeller: the name stored
    with each label (default: the login name); weights: the model's checkpoint; match_by: passed to
    PredictionsFile (how the file names images)."""
    rv = Review(dataset_path, predictions, classes, score_threshold, labeller, model, weights, match_by)
    app = FastAPI(title="tomatovision review", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.review = rv
    _local_only(app, set(allowed_hosts))

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    _frame_routes(app, rv)
    _image_routes(app, rv)
    _label_routes(app, rv)
    _prediction_routes(app, rv)
    return app


def _local_only(app: FastAPI, allowed: set) -> None:
    """Every request must name 127.0.0.1 / localhost as its Host; writes must be JSON from the page's own origin."""
    @app.middleware("http")
    async def local_only(request: Request, call_next):
        host = _hostname(request.headers.get("host") or "")
        if host not in allowed:
            return JSONResponse({"detail": f"host {host!r} refused: the review server answers 127.0.0.1 and "
                                           "localhost only"}, status_code=403)
        if request.method not in ("GET", "HEAD"):
            origin = request.headers.get("origin")
            if origin is not None and _hostname(origin.split("://", 1)[-1]) not in allowed:
                return JSONResponse({"detail": f"origin {origin!r} refused"}, status_code=403)
            if not (request.headers.get("content-type") or "").startswith("application/json"):
                return JSONResponse({"detail": "writes must be application/json"}, status_code=415)
        return await call_next(request)


def _frame_routes(app: FastAPI, rv: Review) -> None:
    """The frame list (filters, sorting) and one frame's detail."""
    @app.get("/api/info")
    def info():
        return rv.info()

    @app.get("/api/frames")
    def frames(split: Optional[str] = None, cls: Optional[str] = Query(None, alias="class"),
               ripeness: Optional[str] = None, error: Optional[Literal[ERROR_FILTERS]] = None,  # type: ignore
               unlabelled: bool = False, sort: Literal[SORTS] = "index",  # type: ignore[valid-type]
               candidates: bool = False):
        """The frames (filtered); sort ``score``: lowest best prediction score first, ``iou``: lowest IoU of a
        labelled fruit first (a miss counts 0); frames without that number last. candidates: only frames with a
        prediction left to accept or reject."""
        if (error is not None or sort != "index" or candidates) and rv.source is None:
            raise HTTPException(422, "the error filter, sorting by score or IoU and the candidates filter need "
                                     "predictions (tomatovision review DATA --predictions FILE.json or --model NAME)")
        out = []
        for i in rv.order:
            s = rv.frame_summary(i)
            if split and s["split"] != split:
                continue
            if cls and cls not in s["classes"]:
                continue
            if ripeness and ripeness not in s["ripeness"]:
                continue
            if error == "misses" and not s["misses"]:
                continue
            if error == "false_positives" and not s["false_positives"]:
                continue
            if error == "any" and not (s["misses"] or s["false_positives"]):
                continue
            if unlabelled and s["n_labelled"] >= s["n_fruits"] and not s["candidate_scores"]:
                continue
            if candidates and not s["candidate_scores"]:
                continue
            out.append(s)
        if sort != "index":
            key = "best_score" if sort == "score" else "min_iou"
            out.sort(key=lambda f: (f[key] is None, f[key] if f[key] is not None else 0, f["index"]))
        return {"frames": out, "total": len(rv.order)}

    @app.get("/api/frames/{image_id}")
    def frame(image_id: int):
        return rv.frame_detail(image_id)


def _image_routes(app: FastAPI, rv: Review) -> None:
    """A frame's images (overlays, depth, its raw millimetres), the colour bar and the fruit under a pixel."""
    @app.get("/api/frames/{image_id}/image.png")
    def image(image_id: int, layer: Literal[fr.LAYERS] = "gt"):  # type: ignore[valid-type]
        rv.rec(image_id)
        s = rv.sample(image_id)
        if layer == "plain":
            img = s.frame.rgb
        elif layer == "pred":
            if rv.source is None:
                raise HTTPException(422, "no predictions loaded (--predictions FILE.json or --model NAME)")
            m = rv.match(image_id)
            if rv.unlabelled(image_id):  # no ground truth: the page draws the candidates itself
                m = fr.FrameMatch(m.predictions)
            img = fr.render_predictions(s, rv.anns(image_id), rv.ds.cat_names, m)
        else:
            img = fr.render_gt(s)
        return Response(fr._png(img), media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.get("/api/frames/{image_id}/depth.png")
    def depth(image_id: int):
        rv.rec(image_id)
        return Response(fr._png(fr.render_depth(rv.sample(image_id))), media_type="image/png",
                        headers={"Cache-Control": "no-cache"})

    @app.get("/api/frames/{image_id}/depth.bin")
    def depth_bin(image_id: int):
        """The depth as little-endian uint16 millimetres, row-major (the page's readout under the cursor)."""
        rv.rec(image_id)
        return Response(fr.depth_mm(rv.sample(image_id)), media_type="application/octet-stream",
                        headers={"Cache-Control": "no-cache"})

    @app.get("/api/colourbar.png")
    def colourbar():
        return Response(fr._png(fr.colour_bar()), media_type="image/png")

    @app.get("/api/frames/{image_id}/at")
    def at(image_id: int, x: Annotated[float, Query(allow_inf_nan=False, ge=-1e6, le=1e6)],
           y: Annotated[float, Query(allow_inf_nan=False, ge=-1e6, le=1e6)]):
        """The fruit under pixel (x, y): the smallest mask holding it, else the smallest box (x, y: finite
        pixel coordinates; nan / inf / 1e400 get a 422 naming the parameter)."""
        from ..instances import decode_mask

        rec = rv.rec(image_id)
        u, v = int(x), int(y)
        hit = None
        if 0 <= u < rec["width"] and 0 <= v < rec["height"]:
            fruits = sorted(rv.fruits(image_id), key=lambda a: a.get("area") or 0)
            for a in fruits:
                bx, by, bw, bh = a["bbox"]
                if bx <= u < bx + bw and by <= v < by + bh and decode_mask(a["_rle"])[v, u]:
                    hit = a["id"]
                    break
            if hit is None:
                boxes = [a for a in fruits if a["bbox"][0] <= x <= a["bbox"][0] + a["bbox"][2]
                         and a["bbox"][1] <= y <= a["bbox"][1] + a["bbox"][3]]
                hit = min(boxes, key=lambda a: a["bbox"][2] * a["bbox"][3])["id"] if boxes else None
        return {"ann_id": hit}


def _label_routes(app: FastAPI, rv: Review) -> None:
    """A person's label of a fruit, undo and reload."""
    @app.put("/api/frames/{image_id}/fruits/{ann_id}/label")
    def put_label(image_id: int, ann_id: int, body: LabelIn = Body(...)):
        rv.rec(image_id)
        values = {k: getattr(body, k) for k in FIELDS if k in body.model_fields_set}
        if not values:
            raise HTTPException(422, f"give at least one of {sorted(FIELDS)}")
        if not rv.store.writable:
            raise HTTPException(403, f"{rv.store.path} is not writable: labelling is off")
        try:
            lab = rv.store.set_label(image_id, ann_id, values, body.version)
        except NotFound as e:
            raise HTTPException(404, e.args[0]) from None
        except StaleFile as e:
            raise HTTPException(409, str(e)) from None
        return {"image_id": image_id, "ann_id": ann_id, "human_label": lab, "version": rv.store.sha256,
                "undo_depth": len(rv.store.undo_stack), "backup": str(rv.store.backup_path)}

    @app.post("/api/undo")
    def undo(body: UndoIn = Body(UndoIn())):
        try:
            ch = rv.store.undo(body.version)
        except NothingToUndo as e:
            raise HTTPException(400, str(e)) from None
        except StaleFile as e:
            raise HTTPException(409, str(e)) from None
        if ch.kind != "label":
            rv.after_write(ch.image_id)
        return {"image_id": ch.image_id, "ann_id": ch.ann_id, "kind": ch.kind,
                "human_label": ch.before if ch.kind == "label" else None,
                "key": None if ch.kind == "label" else
                (ch.after.get("prediction") or {}).get("key", ch.after.get("key")),
                "version": rv.store.sha256, "undo_depth": len(rv.store.undo_stack)}

    @app.post("/api/reload")
    def reload():
        """Read the dataset again (after a refused write): the page then shows what is on disk."""
        try:
            rv.reload()
        except DatasetError as e:
            raise HTTPException(422, f"the dataset on disk is no longer valid: {e}") from None
        return rv.info()


def _prediction_routes(app: FastAPI, rv: Review) -> None:
    """Accept (as it is or corrected) or reject a predicted fruit."""
    def _candidate(image_id: int, key: str) -> dict:
        rv.rec(image_id)
        if rv.source is None:
            raise HTTPException(422, "no predictions to accept or reject: start the page with --predictions "
                                     "FILE.json or --model NAME")
        if not rv.store.writable:
            raise HTTPException(403, f"{rv.store.path} is not writable: labelling is off")
        c = next((c for c in rv.candidates(image_id) if c["key"] == key), None)
        if c is None:
            raise HTTPException(404, f"image {image_id} has no fruit prediction with key {key!r}")
        if c["status"] == "accepted":
            raise HTTPException(409, f"prediction {key} of image {image_id} was accepted already (annotation "
                                     f"{c['ann_id']}); undo to take it back")
        if c["status"] == "rejected":
            raise HTTPException(409, f"prediction {key} of image {image_id} was rejected; undo to bring it back")
        if c["status"] == "labelled":
            raise HTTPException(409, f"prediction {key} of image {image_id} overlaps fruit annotation "
                                     f"{c['ann_id']} (mask IoU {c['iou']}): that fruit is labelled already")
        return c

    def _fresh(version):
        try:
            rv.store.check_fresh(version)
        except StaleFile as e:
            raise HTTPException(409, str(e)) from None

    @app.post("/api/frames/{image_id}/predictions/{key}/accept")
    def accept(image_id: int, key: str, body: AcceptIn = Body(AcceptIn())):
        """Accept a prediction as a fruit annotation, as it is or with a corrected mask (docs/review.md)."""
        c = _candidate(image_id, key)
        rec, inst = rv.rec(image_id), c["_inst"]
        _fresh(body.version)
        predicted = decode_mask(inst.rle)
        mask = predicted
        if body.mask is not None:
            try:
                mask = cd.parse_mask(body.mask, rec["height"], rec["width"])
            except cd.BadMask as e:
                raise HTTPException(422, f"image {image_id}, prediction {key}: {e}") from None
        others = [x["_inst"] for x in rv.candidates(image_id) if x["key"] != key
                  and x["score"] >= rv.source.score_threshold and x["status"] == "candidate"]
        others += [fr.gt_instance(a, rv.ds.cat_names) for a in rv.fruits(image_id)]  # the accepted ones too
        ann = cd.fruit_annotation(rv.sample(image_id), mask, inst, key, rv.source, rv.instances(image_id), others,
                                  rv.fruit_category(), not np.array_equal(mask, predicted), rv.store.labeller,
                                  now_iso(), dataset_settings(rv.ds.doc.get("info")))
        try:
            ann = rv.store.add_fruit(ann, body.version)
        except StaleFile as e:
            raise HTTPException(409, str(e)) from None
        rv.after_write(image_id)
        return {"image_id": image_id, "ann_id": ann["id"], "annotation": ann, "version": rv.store.sha256,
                "undo_depth": len(rv.store.undo_stack)}

    @app.post("/api/frames/{image_id}/predictions/{key}/reject")
    def reject(image_id: int, key: str, body: UndoIn = Body(UndoIn())):
        """Hide a prediction: recorded under info.review.rejected, so it is not offered again."""
        c = _candidate(image_id, key)
        _fresh(body.version)
        try:
            r = rv.store.reject({"image_id": image_id, "key": key, "score": c["score"], "bbox": c["bbox"],
                                 "source": rv.source.describe()["source"]}, body.version)
        except StaleFile as e:
            raise HTTPException(409, str(e)) from None
        rv.after_write(image_id)
        return {"image_id": image_id, "rejected": r, "version": rv.store.sha256,
                "undo_depth": len(rv.store.undo_stack)}




def check_host(host: str) -> str:
    """The address to bind: 127.0.0.1 for '127.0.0.1' or 'localhost'; HostRefused for anything else."""
    if host not in LOCAL_HOSTS:
        raise HostRefused(f"refusing to serve on {host!r}: the review page writes annotations.json and has no "
                          "log-in, so it binds 127.0.0.1 only (from another machine use an SSH tunnel: "
                          f"ssh -L {DEFAULT_PORT}:127.0.0.1:{DEFAULT_PORT} HOST)")
    return "127.0.0.1"


def check_port_free(port: int, host: str = "127.0.0.1") -> None:
    """OSError naming the port when it cannot be bound (in use)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as e:
            raise OSError(f"cannot listen on {host}:{port} ({e.strerror}); choose another --port") from None


def make_server(app: FastAPI, port: int = DEFAULT_PORT, host: str = "127.0.0.1", log_level: str = "warning"):
    """A uvicorn Server for the app on 127.0.0.1:port (not started); HostRefused for any other host."""
    import uvicorn

    bind = check_host(host)
    config = uvicorn.Config(app, host=bind, port=port, log_level=log_level, access_log=False, lifespan="off")
    return uvicorn.Server(config)


def serve(app: FastAPI, port: int = DEFAULT_PORT, host: str = "127.0.0.1", log_level: str = "warning") -> None:
    """Run the app until interrupted, on 127.0.0.1 only."""
    make_server(app, port, host, log_level).run()


__all__ = ["HUMAN_KEY", "HostRefused", "LOCAL_HOSTS", "check_host", "create_app", "make_server", "serve"]
