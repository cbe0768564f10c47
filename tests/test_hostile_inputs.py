"""A corpus of bad and hostile inputs: each case mutates a small dataset (or passes a bad argument), runs one
command and checks the exit code (1 bad data, 2 bad usage, 0 a documented acceptance), the words the message
must contain (file and field), that no traceback reached the user, that no input changed and that nothing
appeared outside --out."""
from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
from click.testing import CliRunner

from tomatovision.cli import main

from conftest import write_tiny_dataset  # tests/ is on sys.path (rootdir conftest)

ANN = "annotations.json"


@dataclass
class Case:
    name: str
    args: list[str]  # {ds}: the mutated dataset, {out}: a fresh output path, {tmp}: the case folder
    code: int
    words: tuple[str, ...] = ()
    edit: Callable[[dict], None] | None = None  # mutates annotations.json
    files: Callable[[Path, Path], None] | None = None  # (dataset, case folder): other set-up
    out_may_exist: bool = False
    env: dict | None = None  # environment for the command ({tmp}: the case folder)


def _img(d, k=0):
    return d["images"][k]


def _ann(d, k=0):
    return d["annotations"][k]


def _fruit(d):
    return next(a for a in d["annotations"] if "fruit_3d" in a)


def _set(path: str, value) -> Callable[[dict], None]:
    """An edit setting a dotted path (images.0.width) to value; value DELETE removes the key."""

    def edit(d):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        obj = d
        for k in keys[:-1]:
            obj = obj[k]
        if value is DELETE:
            del obj[keys[-1]]
        else:
            obj[keys[-1]] = value
    return edit


DELETE = object()
INFO = ["dataset", "info", "{ds}"]
EVAL = ["evaluate", "approach", "--data", "{ds}", "--split", "all", "--out", "{out}", "--no-plots", "--no-progress",
        "--resamples", "100"]


def _rewrite(text: str | bytes) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        (ds / ANN).write_bytes(text.encode() if isinstance(text, str) else text)
    return files


def _short_rle(d):
    from tomatovision.instances import encode_mask
    import numpy as np

    m = np.zeros((72, 95), bool)  # one column short of the 72 x 96 image: well-formed, but 72 runs too few
    m[10:20, 10:20] = True
    _ann(d)["segmentation"]["counts"] = encode_mask(m)["counts"]


def _link_out(ds: Path, tmp: Path) -> None:
    """rgb/000001.png becomes a link to a copy outside the dataset folder."""
    shutil.copy(ds / "rgb" / "000001.png", tmp / "elsewhere.png")
    (ds / "rgb" / "000001.png").unlink()
    (ds / "rgb" / "000001.png").symlink_to(tmp / "elsewhere.png")


def _link_inside(ds: Path) -> None:
    shutil.move(ds / "rgb" / "000001.png", ds / "rgb" / "real.png")
    (ds / "rgb" / "000001.png").symlink_to("real.png")


def _suite(baseline: str) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        (tmp / "s.toml").write_text(f'name = "s"\ndata = "{ds}"\nsplit = "all"\nbaseline = "b.json"\n'
                                    '[estimators]\nmasks = ["gt"]\n[metrics]\n"a.b" = {direction = "higher"}\n')
        (tmp / "b.json").write_text(baseline)
    return files


def _coco(edit) -> Callable[[Path, Path], None]:
    """A plain COCO json of the dataset (file names relative to it), with one edit."""
    def files(ds, tmp):
        doc = json.loads((ds / ANN).read_text())
        for a in doc["annotations"]:
            a.pop("fruit_3d", None)
        edit(doc)
        (tmp / "c.json").write_text(json.dumps(doc))
    return files


CASES = [
    # ---- the annotations file itself
    Case("json-invalid", INFO, 1, (ANN, "<json>"), files=_rewrite("{not json")),
    Case("json-top-list", INFO, 1, (ANN, "<json>", "object"), files=_rewrite("[]")),
    Case("json-deep", INFO, 1, (ANN, "nested too deeply"), files=_rewrite("[" * 200_000 + "]" * 200_000)),
    Case("json-not-utf8", INFO, 1, (ANN, "<json>"), files=_rewrite(b'{"images": "\xff\xfe"}')),
    Case("json-missing", INFO, 1, (ANN,), files=lambda ds, tmp: (ds / ANN).unlink()),
    Case("images-not-list", INFO, 1, (ANN, "images"), edit=_set("images", {})),
    Case("annotations-not-list", INFO, 1, (ANN, "annotations"), edit=_set("annotations", None)),
    Case("categories-not-list", INFO, 1, (ANN, "categories"), edit=_set("categories", "fruit")),
    Case("images-empty", INFO, 1, (ANN, "images", "empty"), edit=_set("images", [])),
    Case("info-not-object", INFO, 1, (ANN, "info"), edit=_set("info", [1])),
    Case("info-image-root-number", INFO, 1, (ANN, "info"), edit=_set("info.image_root", 5)),
    # ---- image records
    Case("image-id-missing", INFO, 1, (ANN, "images[0].id"), edit=_set("images.0.id", DELETE)),
    Case("image-id-string", INFO, 1, (ANN, "images[0].id"), edit=_set("images.0.id", "1")),
    Case("image-id-duplicate", INFO, 1, (ANN, "duplicate image id"), edit=_set("images.1.id", 1)),
    Case("width-negative", INFO, 1, (ANN, "images[0].width/height"), edit=_set("images.0.width", -96)),
    Case("width-string", INFO, 1, (ANN, "images[0].width/height"), edit=_set("images.0.width", "96")),
    Case("height-zero", INFO, 1, (ANN, "images[0].width/height"), edit=_set("images.0.height", 0)),
    Case("file-name-missing", INFO, 1, (ANN, "images[0].file_name"), edit=_set("images.0.file_name", DELETE)),
    Case("file-name-empty", INFO, 1, (ANN, "images[0].file_name"), edit=_set("images.0.file_name", "")),
    Case("file-name-number", INFO, 1, (ANN, "images[0].file_name"), edit=_set("images.0.file_name", 3)),
    Case("file-name-absolute", INFO, 1, (ANN, "images[0].file_name", "inside the dataset"),
         edit=_set("images.0.file_name", "/etc/hostname")),
    Case("file-name-dotdot", INFO, 1, (ANN, "images[0].file_name", "inside the dataset"),
         edit=_set("images.0.file_name", "../ds/rgb/000001.png")),
    Case("depth-file-dotdot", INFO, 1, (ANN, "images[0].depth_file", "inside the dataset"),
         edit=_set("images.0.depth_file", "depth/../../x.png")),
    Case("file-name-link-out", INFO, 1, (ANN, "images[0].file_name", "symbolic link", "--allow-outside"),
         files=lambda ds, tmp: _link_out(ds, tmp)),
    Case("file-name-link-out-allowed", ["--allow-outside", *INFO], 0, ("images: 2",),
         files=lambda ds, tmp: _link_out(ds, tmp)),
    Case("file-name-link-inside-ok", INFO, 0, ("images: 2",),
         files=lambda ds, tmp: _link_inside(ds)),
    Case("image-file-absent", INFO, 1, ("000001.png", "file_name", "not found"),
         files=lambda ds, tmp: (ds / "rgb" / "000001.png").unlink()),
    Case("image-file-corrupt", INFO, 1, ("000001.png", "file_name"),
         files=lambda ds, tmp: (ds / "rgb" / "000001.png").write_bytes(b"\x89PNG garbage")),
    Case("image-file-wrong-size", INFO, 1, ("000001.png", "file_name"),
         files=lambda ds, tmp: shutil.copy(Path(__file__).parents[1] / "docs" / "images" / "dataset-show.png",
                                           ds / "rgb" / "000001.png")),
    Case("depth-file-absent", INFO, 1, ("000001.png", "depth_file"),
         files=lambda ds, tmp: (ds / "depth" / "000001.png").unlink()),
    Case("depth-file-is-rgb", INFO, 1, ("000001.png", "depth_file"),
         files=lambda ds, tmp: shutil.copy(ds / "rgb" / "000001.png", ds / "depth" / "000001.png")),
    Case("intrinsics-missing", INFO, 1, (ANN, "images[0].intrinsics"), edit=_set("images.0.intrinsics", DELETE)),
    Case("intrinsics-list", INFO, 1, (ANN, "images[0].intrinsics"), edit=_set("images.0.intrinsics", [1, 2])),
    *[Case(f"intrinsics-{f}-missing", INFO, 1, (ANN, f"images[0].intrinsics.{f}"),
           edit=_set(f"images.0.intrinsics.{f}", DELETE)) for f in ("fx", "fy", "cx", "cy", "depth_scale")],
    *[Case(f"intrinsics-{f}-string", INFO, 1, (ANN, f"images[0].intrinsics.{f}"),
           edit=_set(f"images.0.intrinsics.{f}", "100")) for f in ("fx", "fy", "cx", "cy")],
    *[Case(f"intrinsics-{f}-nan", INFO, 1, (ANN, f"images[0].intrinsics.{f}"),
           edit=_set(f"images.0.intrinsics.{f}", float("nan"))) for f in ("fx", "cx", "depth_scale")],
    *[Case(f"intrinsics-{f}-negative", INFO, 1, (ANN, f"images[0].intrinsics.{f}"),
           edit=_set(f"images.0.intrinsics.{f}", -1.0)) for f in ("fx", "fy", "depth_scale")],
    Case("intrinsics-depth-scale-huge", INFO, 1, (ANN, "images[0].intrinsics.depth_scale", "plausible"),
         edit=_set("images.0.intrinsics.depth_scale", 1e300)),
    Case("intrinsics-cx-far-outside", INFO, 1, (ANN, "images[0].intrinsics.cx", "plausible"),
         edit=_set("images.0.intrinsics.cx", -1e9)),
    Case("intrinsics-fx-absurd", INFO, 1, (ANN, "images[0].intrinsics.fx", "plausible"),
         edit=_set("images.0.intrinsics.fx", 1e12)),
    Case("intrinsics-size-mismatch", INFO, 1, (ANN, "images[0].intrinsics.width/height"),
         edit=_set("images.0.intrinsics.width", 95)),
    # ---- categories
    Case("category-duplicate-id", INFO, 1, (ANN, "categories"),
         edit=lambda d: d["categories"].append(dict(d["categories"][0]))),
    Case("category-id-string", INFO, 1, (ANN, "categories"), edit=_set("categories.0.id", "1")),
    # ---- annotations
    Case("ann-id-missing", INFO, 1, (ANN, "annotations[0].id"), edit=_set("annotations.0.id", DELETE)),
    Case("ann-id-duplicate", INFO, 1, (ANN, "duplicate annotation id"), edit=_set("annotations.1.id", 1)),
    Case("ann-image-dangling", INFO, 1, (ANN, "image_id", "no image with id 99"),
         edit=_set("annotations.0.image_id", 99)),
    Case("ann-category-unknown", INFO, 1, (ANN, "category_id", "unknown category id 42"),
         edit=_set("annotations.0.category_id", 42)),
    Case("ann-category-bool", INFO, 1, (ANN, "category_id"), edit=_set("annotations.0.category_id", True)),
    Case("bbox-missing", INFO, 1, (ANN, "bbox"), edit=_set("annotations.0.bbox", DELETE)),
    Case("bbox-short", INFO, 1, (ANN, "bbox"), edit=_set("annotations.0.bbox", [1, 2, 3])),
    Case("bbox-strings", INFO, 1, (ANN, "bbox"), edit=_set("annotations.0.bbox", ["1", "2", "3", "4"])),
    Case("bbox-negative-size", INFO, 1, (ANN, "bbox", "negative"), edit=_set("annotations.0.bbox", [1, 1, -5, 5])),
    Case("bbox-nan", INFO, 1, (ANN, "bbox"), edit=_set("annotations.0.bbox", [1, 1, float("nan"), 5])),
    Case("bbox-outside", INFO, 1, (ANN, "bbox", "outside"), edit=_set("annotations.0.bbox", [90, 60, 30, 30])),
    Case("area-negative", INFO, 1, (ANN, "annotations[0](id=1).area"), edit=_set("annotations.0.area", -4)),
    Case("area-string", INFO, 1, (ANN, "area"), edit=_set("annotations.0.area", "big")),
    Case("area-nan", INFO, 1, (ANN, "area"), edit=_set("annotations.0.area", float("nan"))),
    Case("segmentation-missing", INFO, 1, (ANN, "segmentation"), edit=_set("annotations.0.segmentation", DELETE)),
    Case("segmentation-number", INFO, 1, (ANN, "segmentation"), edit=_set("annotations.0.segmentation", 3)),
    Case("rle-size-mismatch", INFO, 1, (ANN, "segmentation.size"),
         edit=_set("annotations.0.segmentation.size", [10, 10])),
    Case("rle-short-string", INFO, 1, (ANN, "segmentation.counts", "sum to"), edit=_short_rle),
    Case("rle-non-ascii", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", "ab\u00e9c")),
    Case("rle-bad-chars", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", "~~~~")),
    Case("rle-truncated", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", "hR18n1")),
    Case("rle-empty-string", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", "")),
    Case("rle-counts-number", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", 12)),
    Case("rle-list-wrong-sum", INFO, 1, (ANN, "segmentation.counts", "sum to"),
         edit=_set("annotations.0.segmentation.counts", [10, 20, 30])),
    Case("rle-list-negative", INFO, 1, (ANN, "segmentation.counts"),
         edit=_set("annotations.0.segmentation.counts", [-1, 6913])),
    Case("polygon-odd", INFO, 1, (ANN, "segmentation", "polygon"),
         edit=_set("annotations.0.segmentation", [[1, 2, 3, 4, 5, 6, 7]])),
    Case("polygon-short", INFO, 1, (ANN, "segmentation", "polygon"),
         edit=_set("annotations.0.segmentation", [[1, 2, 3, 4]])),
    Case("polygon-outside", INFO, 1, (ANN, "segmentation", "outside"),
         edit=_set("annotations.0.segmentation", [[1, 2, 300, 4, 5, 60]])),
    Case("polygon-nan", INFO, 1, (ANN, "segmentation"),
         edit=_set("annotations.0.segmentation", [[1, 2, float("nan"), 4, 5, 6]])),
    Case("fruit-id-string", INFO, 1, (ANN, "fruit_id"), edit=_set("annotations.0.fruit_id", "1")),
    Case("score-nan", INFO, 1, (ANN, "score"), edit=_set("annotations.0.score", float("nan"))),
    # ---- 3D fruit labels
    Case("fruit3d-center-short", INFO, 1, (ANN, "fruit_3d"), edit=lambda d: _fruit(d)["fruit_3d"].update(center=[0, 0])),
    Case("fruit3d-center-nan", INFO, 1, (ANN, "fruit_3d.center"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(center=[0, float("nan"), 0.3])),
    Case("fruit3d-semi-axes-zero", INFO, 1, (ANN, "fruit_3d.semi_axes", "positive"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(semi_axes=[0.03, 0.0, 0.03])),
    Case("fruit3d-semi-axes-negative", INFO, 1, (ANN, "fruit_3d.semi_axes", "positive"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(semi_axes=[-0.03, 0.03, 0.03])),
    Case("fruit3d-phi-nan", INFO, 1, (ANN, "fruit_3d.phi_deg"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(phi_deg=float("nan"))),
    Case("fruit3d-phi-string", INFO, 1, (ANN, "fruit_3d"), edit=lambda d: _fruit(d)["fruit_3d"].update(phi_deg="x")),
    Case("fruit3d-approach-unknown", INFO, 1, (ANN, "fruit_3d", "approach"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(approach="up")),
    Case("fruit3d-category-unknown", INFO, 1, (ANN, "fruit_3d", "category"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(category="IV")),
    Case("fruit3d-missing-key", INFO, 1, (ANN, "fruit_3d"), edit=lambda d: _fruit(d)["fruit_3d"].pop("center")),
    Case("fruit3d-id-mismatch", INFO, 1, (ANN, "fruit_3d.fruit_id"),
         edit=lambda d: _fruit(d)["fruit_3d"].update(fruit_id=999)),
    Case("fruit3d-not-object", INFO, 1, (ANN, "fruit_3d"), edit=lambda d: _fruit(d).update(fruit_3d=[1, 2])),
    # ---- bad arguments (exit 2)
    Case("limit-zero", EVAL + ["--limit", "0"], 2, ("--limit",)),
    Case("limit-negative", EVAL + ["--limit", "-1"], 2, ("--limit",)),
    Case("resamples-zero", [*EVAL[:-2], "--resamples", "0"], 2, ("--resamples",)),
    Case("methods-unknown", EVAL + ["--methods", "magic"], 2, ("--methods", "magic")),
    Case("split-unknown", ["evaluate", "approach", "--data", "{ds}", "--split", "nope", "--out", "{out}"], 1,
         (ANN, "split", "nope")),
    Case("masks-unknown-model", EVAL + ["--masks", "no-such-model"], 2, ("no-such-model",)),
    Case("eval-out-not-empty", EVAL, 2, ("not empty", "--overwrite"),
         files=lambda ds, tmp: ((tmp / "out").mkdir(), (tmp / "out" / "metrics.json").write_text("{}")),
         out_may_exist=True),
    Case("eval-out-is-a-file", EVAL, 2, ("--out", "is a file"), files=lambda ds, tmp: (tmp / "out").write_text("x"),
         out_may_exist=True),
    Case("eval-out-inside-dataset", [*EVAL[:7], "{ds}/report", *EVAL[8:]], 2, ("overlaps the input",)),
    Case("eval-out-is-the-dataset", [*EVAL[:7], "{ds}", *EVAL[8:], "--overwrite"], 2, ("overlaps the input",)),
    Case("eval-unknown-data", ["evaluate", "pose", "--data", "{tmp}/none", "--out", "{out}"], 1,
         ("no such folder: ", "is not a dataset folder")),
    Case("show-out-no-extension", ["dataset", "show", "{ds}", "--frame", "0", "--out", "{tmp}/x"], 2, ("--out", ".png")),
    Case("show-frame-out-of-range", ["dataset", "show", "{ds}", "--frame", "5", "--out", "{out}.png"], 2, ("0..1",)),
    Case("build-unknown-card", ["dataset", "build", "no-such-card"], 1, ("no dataset card named",)),
    Case("build-card-path-traversal", ["dataset", "build", "../../etc/passwd"], 1, ("is not a dataset folder",)),
    Case("synth-out-not-empty", ["synth", "--out", "{ds}", "--frames", "1"], 2, ("not empty",)),
    Case("synth-noise-nan", ["synth", "--out", "{out}", "--frames", "1", "--noise-scale", "nan"], 2,
         ("--noise-scale",)),
    Case("synth-frames-zero", ["synth", "--out", "{out}", "--frames", "0"], 2, ("--frames",)),
    Case("verify-no-card", ["dataset", "verify", "{ds}"], 2, ("--against",)),
    Case("verify-bad-fingerprint", ["dataset", "verify", "{ds}", "--against", "{tmp}/fp.json"], 1,
         ("fp.json", "fingerprint_version"), files=lambda ds, tmp: (tmp / "fp.json").write_text('{"a": 1}')),
    Case("evaluate-all-bad-config", ["evaluate", "all", "--config", "{tmp}/c.toml", "--out", "{out}"], 2,
         ("c.toml", "<encoding>"), files=lambda ds, tmp: (tmp / "c.toml").write_bytes(b"data = '\xff'")),
    Case("evaluate-all-unknown-key", ["evaluate", "all", "--config", "{tmp}/c.toml", "--out", "{out}"], 2,
         ("c.toml", "nonsense", "unknown key"), files=lambda ds, tmp: (tmp / "c.toml").write_text("nonsense = 1\n")),
    Case("evaluate-all-run-id-path", ["evaluate", "all", "--run-id", "../x", "--out", "{out}"], 2, ("--run-id",)),
    # ---- export: the split is a folder name, never a path; never into its own source
    Case("export-split-dotdot", ["dataset", "export", "yolo", "{ds}", "--out", "{out}"], 1,
         (ANN, "split", "not a split name"), edit=_set("images.0.split", "../../../ds/rgb")),
    Case("export-split-absolute", ["dataset", "export", "yolo", "{ds}", "--out", "{out}"], 1,
         (ANN, "split", "not a split name"), edit=_set("images.0.split", "/tmp/evil")),
    Case("export-into-source", ["dataset", "export", "yolo", "{ds}", "--out", "{ds}/rgb", "--overwrite"], 2,
         ("overlaps the input",)),
    Case("export-over-source", ["dataset", "export", "yolo", "{ds}/sub", "--out", "{ds}", "--overwrite"], 2,
         ("overlaps the input",),
         files=lambda ds, tmp: (shutil.copytree(ds, ds / "sub"))),
    Case("export-out-not-empty", ["dataset", "export", "yolo", "{ds}", "--out", "{tmp}/y"], 2, ("not empty",),
         files=lambda ds, tmp: ((tmp / "y").mkdir(), (tmp / "y" / "keep.txt").write_text("mine"))),
    # ---- estimator evaluations on data that cannot answer
    Case("approach-rgb-only", EVAL, 1, (ANN, "fruit_3d", "3D label"),
         edit=lambda d: [a.pop("fruit_3d", None) for a in d["annotations"]]),
    Case("position-no-depth", ["evaluate", "position", "--data", "{ds}", "--split", "all", "--out", "{out}"], 1,
         (ANN, "depth"), edit=lambda d: [r.pop("depth_file") for r in d["images"]]),
    # ---- regression suites and baselines: checked before any stage runs
    *[Case(f"regress-baseline-{name}", ["regress", "{tmp}/s.toml"], 2, ("b.json", word), files=_suite(body))
      for name, body, word in (("empty-metrics", '{"metrics": {}}', "empty"), ("list", "[1, 2]", "object"),
                               ("number", "3", "object"), ("strings", '{"metrics": {"a.b": {"expected": "x", '
                                                                     '"direction": "higher", "allowed": "y"}}}',
                                                          "finite number"),
                               ("missing-suite-metric", '{"metrics": {"other": {"expected": 1, "direction": '
                                                        '"higher", "allowed": 0}}}', "lacks"),
                               ("bad-direction", '{"metrics": {"a.b": {"expected": 1, "direction": "up", '
                                                 '"allowed": 0}}}', "direction"),
                               ("negative-allowed", '{"metrics": {"a.b": {"expected": 1, "direction": "higher", '
                                                    '"allowed": -1}}}', "allowed"))],
    Case("regress-suite-not-utf8", ["regress", "{tmp}/s.toml"], 2, ("s.toml", "<encoding>"),
         files=lambda ds, tmp: (tmp / "s.toml").write_bytes(b"name = '\xff'")),
    Case("evaluate-all-run-id-exists", ["evaluate", "all", "--run-id", "r1", "--out", "{out}"], 2, ("exists",),
         files=lambda ds, tmp: ((tmp / "out" / "r1").mkdir(parents=True),
                                (tmp / "out" / "r1" / "metrics.json").write_text("{}")), out_may_exist=True),
    # ---- importers share the loader's checks; lenient mode counts what it skips
    Case("import-coco-short-rle", ["dataset", "import", "coco", "--json", "{tmp}/c.json", "--images", "{ds}",
                                   "--out", "{out}"], 1, ("c.json", "counts", "sum to"), files=_coco(_short_rle)),
    Case("import-coco-short-rle-lenient", ["dataset", "import", "coco", "--json", "{tmp}/c.json", "--images", "{ds}",
                                           "--out", "{out}", "--lenient"], 0, ("1 skipped",), files=_coco(_short_rle)),
    Case("import-coco-non-ascii-lenient", ["dataset", "import", "coco", "--json", "{tmp}/c.json", "--images",
                                           "{ds}", "--out", "{out}", "--lenient"], 0, ("1 skipped",),
         files=_coco(_set("annotations.0.segmentation.counts", "\u00e9\u00e9"))),
    # ---- accepted as valid (documented)
    Case("area-missing-taken-from-mask", INFO, 0, ("images: 2",), edit=_set("annotations.0.area", DELETE)),
    Case("unknown-extra-field-kept", INFO, 0, ("images: 2",), edit=_set("annotations.0.note", "hand-checked")),
]


# ---- issue 22: publish, train, cards, Ray, predictions files, checkpoints, the loader's new checks, VOC -----
_CKPT: list[Path] = []


def _valid_checkpoint() -> Path:
    """A small valid faster-rcnn checkpoint (untrained MobileNetV3 network, fp16), made once per session."""
    if not _CKPT:
        import tempfile

        from tomatovision.models import weights as W
        from tomatovision.models.faster_rcnn import FasterRCNN

        m = FasterRCNN(untrained=True, device="cpu", fpn_channels=32, box_head_dim=32, min_size=64)
        p = Path(tempfile.mkdtemp(prefix="tv-ckpt-")) / "ck.pt"
        W.save_checkpoint(p, m.net.state_dict(), {"model": "faster-rcnn", "classes": ["fruit"], "min_size": 64})
        _CKPT.append(p)
    return _CKPT[0]


def _weights_dir(tmp: Path) -> None:
    """A shipped faster-rcnn in {tmp}/weights (its manifest names it): what a bad publish must not touch."""
    from tomatovision.models import weights as W

    w = tmp / "weights"
    w.mkdir()
    shutil.copy(_valid_checkpoint(), w / "shipped.pt")
    (w / "manifest.json").write_text(json.dumps({"weights": [{
        "name": "shipped", "model": "faster-rcnn", "file": "shipped.pt", "sha256": W.sha256(w / "shipped.pt"),
        "classes": ["fruit"], "default": True, "score_threshold": 0.5, "architecture": "fasterrcnn_mobilenet",
        "input_size": 64, "dataset": {"card": "x"}, "command": "", "metrics": {}}]}))


def _ckpt(kind: str) -> Callable[[Path, Path], None]:
    """{tmp}/ck.pt: ``valid``, ``flipped`` (one bit of a tensor changed: the zip CRC fails), ``garbage``,
    ``empty`` or ``yolo`` (a pickle naming ultralytics classes, as an ultralytics checkpoint); and weights/."""
    def files(ds, tmp):
        import zipfile

        _weights_dir(tmp)
        dst = tmp / "ck.pt"
        if kind in ("valid", "flipped"):
            shutil.copy(_valid_checkpoint(), dst)
            if kind == "flipped":
                with zipfile.ZipFile(dst) as z:
                    info = max(z.infolist(), key=lambda i: i.file_size)
                raw = bytearray(dst.read_bytes())
                raw[info.header_offset + 30 + len(info.filename) + len(info.extra) + info.file_size // 2] ^= 0x10
                dst.write_bytes(bytes(raw))
        elif kind == "garbage":
            dst.write_bytes(b"not a checkpoint" * 64)
        elif kind == "empty":
            dst.write_bytes(b"")
        elif kind == "yolo":
            with zipfile.ZipFile(dst, "w") as z:
                z.writestr("ck/data.pkl", b"\x80\x02cultralytics.nn.tasks\nSegmentationModel\nq\x00)\x81q\x01.")
                z.writestr("ck/version", "3\n")
    return files


_WENV = {"TOMATOVISION_WEIGHTS": "{tmp}/weights"}
PUB = ["models", "publish", "faster-rcnn", "{tmp}/ck.pt", "--data", "{ds}"]


def _card(body: str) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        (tmp / "c.yaml").write_text(body)
    return files


def _preds(recs) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        (tmp / "p.json").write_text(recs if isinstance(recs, str) else json.dumps(recs))
    return files


def _p(image_id=1, bbox=(10, 10, 20, 20), score=0.9, category_id=1, **kw):
    return {"image_id": image_id, "category_id": category_id, "bbox": list(bbox), "score": score, **kw}


PRED = ["evaluate", "detection", "--data", "{ds}", "--split", "all", "--predictions", "{tmp}/p.json", "--out",
        "{out}", "--no-plots", "--no-progress"]
WEV = ["evaluate", "detection", "--data", "{ds}", "--split", "all", "--model", "faster-rcnn", "--weights",
       "{tmp}/ck.pt", "--out", "{out}", "--no-plots", "--no-progress"]
TRAIN = ["train", "faster-rcnn", "--data", "{ds}", "--epochs", "1", "--imgsz", "64", "--batch", "2", "--out", "{out}",
         "--no-progress"]


def _earlier_run(name: str) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        (tmp / "out").mkdir()
        (tmp / "out" / name).write_bytes(b"an earlier run's " + name.encode())
    return files


def _voc(edit=None) -> Callable[[Path, Path], None]:
    def files(ds, tmp):
        import cv2
        import numpy as np

        v = tmp / "voc"
        (v / "Annotations").mkdir(parents=True)
        (v / "JPEGImages").mkdir()
        cv2.imwrite(str(v / "JPEGImages" / "a.jpg"), np.zeros((20, 30, 3), np.uint8))
        xml = ("<annotation><filename>a.jpg</filename><size><width>30</width><height>20</height></size><object>"
               "<name>tomato</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>10</xmax><ymax>10</ymax></bndbox>"
               "</object></annotation>")
        (v / "Annotations" / "a.xml").write_text(edit(xml) if edit else xml)
    return files


def _fifo(ds, tmp):
    import os

    (ds / "rgb" / "000001.png").unlink()
    os.mkfifo(ds / "rgb" / "000001.png")


def _loop(ds, tmp):
    (ds / "rgb" / "000001.png").unlink()
    (ds / "rgb" / "000001.png").symlink_to("loop2.png")
    (ds / "rgb" / "loop2.png").symlink_to("000001.png")


CASES += [
    # ---- models publish: validate everything first, then write beside and rename
    Case("publish-garbage-checkpoint", [*PUB, "--name", "shipped"], 1, ("ck.pt", "cannot read the checkpoint"),
         files=_ckpt("garbage"), env=_WENV),
    Case("publish-empty-checkpoint", [*PUB, "--name", "shipped"], 1, ("ck.pt",), files=_ckpt("empty"), env=_WENV),
    Case("publish-flipped-bit", [*PUB, "--name", "shipped"], 1, ("CRC-32",), files=_ckpt("flipped"), env=_WENV),
    Case("publish-yolo-checkpoint-to-faster-rcnn", [*PUB, "--name", "shipped"], 1, ("ultralytics", "yolo-seg"),
         files=_ckpt("yolo"), env=_WENV),
    Case("publish-no-test-split", [*PUB, "--name", "shipped"], 1, ("no image in split 'test'",),
         files=_ckpt("valid"), env=_WENV),
    Case("publish-name-traversal", [*PUB, "--name", "../../x"], 1, ("--name", "no folder"), files=_ckpt("valid"),
         env=_WENV),
    Case("publish-name-slash", [*PUB, "--name", "a/b"], 1, ("--name",), files=_ckpt("valid"), env=_WENV),
    Case("publish-name-dotdot", [*PUB, "--name", ".."], 1, ("--name",), files=_ckpt("valid"), env=_WENV),
    Case("publish-name-empty", [*PUB, "--name", ""], 1, ("--name",), files=_ckpt("valid"), env=_WENV),
    Case("publish-name-nul", [*PUB, "--name", "a\x00b"], 1, ("--name",), files=_ckpt("valid"), env=_WENV),
    Case("publish-unknown-model", ["models", "publish", "detr", "{tmp}/ck.pt", "--name", "x", "--data", "{ds}"], 1,
         ("unknown model",), files=_ckpt("valid"), env=_WENV),
    Case("publish-missing-checkpoint", ["models", "publish", "faster-rcnn", "{tmp}/none.pt", "--name", "x"], 2,
         ("none.pt",), files=lambda ds, tmp: _weights_dir(tmp), env=_WENV),
    Case("publish-data-missing", ["models", "publish", "faster-rcnn", "{tmp}/ck.pt", "--name", "x", "--data",
                                  "{tmp}/none"], 1, ("is not a dataset folder",), files=_ckpt("valid"), env=_WENV),
    Case("publish-also-missing", [*PUB, "--name", "x", "--also", "{tmp}/none"], 1, ("is not a dataset folder",),
         files=_ckpt("valid"), env=_WENV),
    Case("publish-target-precision-2", [*PUB, "--name", "x", "--target-precision", "2"], 2,
         ("--target-precision",), files=_ckpt("valid"), env=_WENV),
    # ---- train: an earlier run is kept, --out is checked before any work, a refused run leaves nothing
    Case("train-out-holds-model", TRAIN, 2, ("holds an earlier run", "model.pt", "--resume", "--overwrite"),
         files=_earlier_run("model.pt"), out_may_exist=True),
    Case("train-out-holds-last", TRAIN, 2, ("holds an earlier run", "last.pt"), files=_earlier_run("last.pt"),
         out_may_exist=True),
    Case("train-out-is-a-file", TRAIN, 2, ("is a file",), files=lambda ds, tmp: (tmp / "out").write_text("x"),
         out_may_exist=True),
    Case("train-out-under-a-file", [*TRAIN[:-3], "--out", "{tmp}/f/x", "--no-progress"], 2, ("cannot be written",),
         files=lambda ds, tmp: (tmp / "f").write_text("x")),
    Case("train-data-quota-not-int", [*TRAIN[:2], "--data", "{ds}@x", *TRAIN[4:]], 1, ("frames per epoch",)),
    Case("train-data-empty-name", [*TRAIN[:2], "--data", ",{ds}", *TRAIN[4:]], 1, ("empty dataset name",)),
    Case("train-data-missing", [*TRAIN[:2], "--data", "{tmp}/none", *TRAIN[4:]], 1, ("is not a dataset folder",)),
    Case("train-split-missing", [*TRAIN, "--split", "test"], 1, ("no image in split 'test'",)),
    Case("train-scales-not-int", [*TRAIN, "--scales", "320,abc"], 2, ("--scales",)),
    Case("train-scales-too-small", [*TRAIN, "--scales", "32"], 2, ("--scales", ">= 64")),
    Case("train-epochs-zero", [*TRAIN[:4], "--epochs", "0", *TRAIN[6:]], 2, ("--epochs",)),
    Case("train-lr-negative", [*TRAIN, "--lr", "-1"], 2, ("--lr",)),
    Case("train-mosaic-2", [*TRAIN, "--mosaic", "2"], 2, ("--mosaic",)),
    Case("train-arch-unknown", [*TRAIN, "--arch", "vgg"], 2, ("--arch",)),
    Case("train-weights-garbage", [*TRAIN, "--weights", "{tmp}/ck.pt"], 1, ("ck.pt", "cannot read"),
         files=_ckpt("garbage"), env=_WENV),
    Case("train-weights-flipped-bit", [*TRAIN, "--weights", "{tmp}/ck.pt"], 1, ("CRC-32",), files=_ckpt("flipped"),
         env=_WENV),
    # ---- cards: their files stay in the cards folder
    Case("card-fingerprint-traversal", ["dataset", "build", "{tmp}/c.yaml"], 1, ("fingerprint", "plain file name"),
         files=_card("name: x\ngenerator: {}\nseed: 1\nframes: 1\nsplits: {test: 1}\n"
                     "fingerprint: ../../victim.json.gz\n")),
    Case("card-fingerprint-absolute", ["dataset", "build", "{tmp}/c.yaml"], 1, ("fingerprint",),
         files=_card("name: x\ngenerator: {}\nseed: 1\nframes: 1\nsplits: {test: 1}\nfingerprint: /etc/x.gz\n")),
    Case("card-split-file-traversal", ["dataset", "build", "{tmp}/c.yaml"], 1, ("split_file",),
         files=_card("name: x\nsource: {folder: nowhere}\nsplit_file: ../s.json\n")),
    Case("card-test-copy-absolute", ["dataset", "build", "{tmp}/c.yaml"], 1, ("test_copy",),
         files=_card("name: x\nsource: {folder: nowhere}\ntest_copy: /tmp\n")),
    Case("card-source-not-mapping", ["dataset", "build", "{tmp}/c.yaml"], 1, ("source", "mapping"),
         files=_card("name: x\nsource: ../shared\n")),
    Case("card-name-traversal", ["dataset", "build", "{tmp}/c.yaml"], 1, ("name",),
         files=_card("name: ../x\ngenerator: {}\nseed: 1\nframes: 1\nsplits: {test: 1}\n")),
    Case("card-yaml-path-missing", ["dataset", "build", "{tmp}/none.yaml"], 1, ("is not a dataset folder",)),
    Case("verify-folder-missing", ["dataset", "verify", "{tmp}/none"], 1, ("is not a dataset folder",)),
    Case("info-folder-missing", ["dataset", "info", "{tmp}/none"], 1, ("is not a dataset folder",)),
    # ---- Ray: a cluster that cannot be joined is a one-line error
    Case("ray-address-unreachable", ["evaluate", "approach", "--data", "{ds}", "--split", "all", "--engine", "ray",
                                     "--address", "127.0.0.1:1", "--out", "{out}", "--no-plots", "--no-progress",
                                     "--resamples", "100"], 1, ("--address 127.0.0.1:1", "nothing answers", "--engine local")),
    Case("ray-address-without-engine", [*EVAL, "--address", "127.0.0.1:1"], 2, ("--engine ray",)),
    # ---- predictions files: every record checked, what is not scored counted, nothing matched is an error
    Case("pred-ids-match-nothing", PRED, 1, ("p.json", "image_id", "no prediction names an image"),
         files=_preds([_p(image_id=99)])),
    Case("pred-ids-zero-based", PRED, 1, ("0-based",), files=_preds([_p(image_id=0)])),
    Case("pred-box-outside-image", PRED, 1, ("p.json", "[0].bbox", "outside image 1"),
         files=_preds([_p(bbox=(500, 10, 20, 20))])),
    Case("pred-box-larger-than-image", PRED, 1, ("[0].bbox", "another image size"),
         files=_preds([_p(bbox=(0, 0, 960, 720))])),
    Case("pred-empty-list", PRED, 1, ("p.json", "empty list"), files=_preds([])),
    Case("pred-classes-duplicate", [*PRED, "--classes", "1=fruit,1=peduncle"], 2, ("twice",),
         files=_preds([_p()])),
    Case("pred-classes-unknown-class", [*PRED, "--classes", "1=banana"], 2, ("--classes",), files=_preds([_p()])),
    Case("pred-score-nan", PRED, 1, ("[0].score",), files=_preds('[{"image_id": 1, "category_id": 1, '
                                                                 '"bbox": [1, 1, 5, 5], "score": NaN}]')),
    Case("pred-score-above-one", PRED, 1, ("[0].score",), files=_preds([_p(score=2.0)])),
    Case("pred-not-a-list", PRED, 1, ("p.json", "list"), files=_preds({"a": 1})),
    Case("pred-category-unmapped", PRED, 1, ("category_id", "--classes"), files=_preds([_p(category_id=77)])),
    Case("pred-bbox-negative-size", PRED, 1, ("[0].bbox",), files=_preds([_p(bbox=(1, 1, -5, 5))])),
    Case("pred-segmentation-malformed", PRED, 1, ("[0].segmentation",), files=_preds([_p(segmentation=[1, 2])])),
    Case("pred-image-id-string", PRED, 1, ("[0].image_id",), files=_preds([_p(image_id="1")])),
    Case("pred-file-missing", PRED, 1, ("p.json", "not found")),
    Case("pred-some-ids-unknown-counted", PRED, 0, ("ids the dataset does not have: 1", "[99]"),
         files=_preds([_p(), _p(image_id=99)])),
    # ---- a user's checkpoint: integrity and kind before it is scored
    Case("weights-flipped-bit", WEV, 1, ("ck.pt", "CRC-32"), files=_ckpt("flipped"), env=_WENV),
    Case("weights-garbage", WEV, 1, ("ck.pt", "cannot read"), files=_ckpt("garbage"), env=_WENV),
    Case("weights-empty", WEV, 1, ("ck.pt",), files=_ckpt("empty"), env=_WENV),
    Case("weights-yolo-to-faster-rcnn", WEV, 1, ("ultralytics", "yolo-seg"), files=_ckpt("yolo"), env=_WENV),
    # ---- the loader: one validation of each input kind
    Case("split-integer", INFO, 1, (ANN, "images[0].split", "not a split name"), edit=_set("images.0.split", 3)),
    Case("split-path", INFO, 1, ("images[0].split", "not a split name"), edit=_set("images.0.split", "../x")),
    Case("file-name-nul", INFO, 1, ("images[0].file_name", "NUL"), edit=_set("images.0.file_name", "rgb/a\x00.png")),
    Case("depth-file-nul", INFO, 1, ("images[0].depth_file", "NUL"), edit=_set("images.0.depth_file", "d\x00.png")),
    Case("file-name-newline", INFO, 1, ("images[0].file_name", "control character"),
         edit=_set("images.0.file_name", "rgb/a\n.png")),
    Case("file-name-fifo", INFO, 1, ("000001.png", "not a regular file"), files=_fifo),
    Case("file-name-link-loop", INFO, 1, ("000001.png",), files=_loop),
    Case("fruit3d-center-string", INFO, 1, ("fruit_3d.center", "list of 3 finite numbers"),
         edit=lambda d: _fruit(d)["fruit_3d"].__setitem__("center", "123")),
    Case("fruit3d-center-two", INFO, 1, ("fruit_3d.center",),
         edit=lambda d: _fruit(d)["fruit_3d"].__setitem__("center", [0.1, 0.2])),
    Case("fruit3d-a-number", INFO, 1, ("fruit_3d", "object"), edit=lambda d: _fruit(d).__setitem__("fruit_3d", 5)),
    Case("attributes-null", INFO, 1, ("annotations[0]", "attributes"), edit=_set("annotations.0.attributes", None)),
    Case("box-only-undeclared", INFO, 1, ("segmentation", "info.masks false"),
         edit=_set("annotations.0.segmentation", DELETE)),
    Case("info-masks-not-bool", INFO, 1, ("info.masks",), edit=_set("info.masks", "no")),
    # ---- Pascal VOC and the importers' maps
    Case("import-voc-no-annotations", ["dataset", "import", "voc", "{tmp}", "--out", "{out}"], 1, ("Annotations",)),
    Case("import-voc-bad-xml", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{out}"], 1, ("a.xml", "<xml>"),
         files=_voc(lambda x: x[:-5])),
    Case("import-voc-box-outside", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{out}"], 1,
         ("a.xml", "bndbox", "outside"), files=_voc(lambda x: x.replace("<xmax>10", "<xmax>99"))),
    Case("import-voc-bad-split", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{out}", "--split", "x"], 2,
         ("--split",), files=_voc()),
    Case("import-voc-ok", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{out}"], 0, ("1 images",),
         files=_voc()),
    Case("eval-out-under-a-file", [*EVAL[:7], "{tmp}/f/out", *EVAL[8:]], 2, ("is a file, not a folder",),
         files=lambda ds, tmp: (tmp / "f").write_text("x")),
    Case("import-voc-out-under-a-file", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{tmp}/f/o"], 2,
         ("is a file, not a folder",), files=lambda ds, tmp: (_voc()(ds, tmp), (tmp / "f").write_text("x"))),
    Case("import-map-twice", ["dataset", "import", "voc", "{tmp}/voc", "--out", "{out}", "--map", "tomato=fruit",
                              "--map", "tomato=none"], 2, ("mapped twice",), files=_voc()),
]


# ---- issue 23: foreign predictions matched by file name, unlabelled datasets, unknown models, path typos --------
POS = ["evaluate", "position", "--data", "{ds}", "--split", "all", "--masks", "{tmp}/p.json", "--out", "{out}",
       "--no-plots", "--no-progress", "--resamples", "100"]
NO_LABELS = ("annotations.json", "annotations", "no labels", "tomatovision predict", "tomatovision review")


def _f(name, **kw):
    """A prediction naming its image by file name."""
    return {k: v for k, v in _p(**kw).items() if k != "image_id"} | {"file_name": name}


def _same_base_name(ds, tmp):
    """Image 2 becomes sub/000001.png: two images of base name 000001.png."""
    (ds / "sub").mkdir()
    shutil.copy(ds / "rgb" / "000002.png", ds / "sub" / "000001.png")
    doc = json.loads((ds / ANN).read_text())
    doc["images"][1]["file_name"] = "sub/000001.png"
    (ds / ANN).write_text(json.dumps(doc))
    _preds([_f("000001.png")])(ds, tmp)


def _unlabelled(d):
    d["annotations"] = []


CASES += [
    Case("pred-match-by-file-name", [*PRED, "--match-by", "file_name"], 0,
         ("file names the dataset does not have: 1", "['elsewhere.png']"),
         files=_preds([_f("rgb/000001.png"), _f("/other/machine/rgb/000002.png"), _f("elsewhere.png")])),
    Case("pred-match-by-file-name-image-id-string", [*PRED, "--match-by", "file_name"], 0,
         ("file names the dataset does not have: 0",),
         files=_preds([_p(image_id="000001.png")])),
    Case("pred-match-by-file-name-missing", [*PRED, "--match-by", "file_name"], 1, ("p.json", "[0].file_name"),
         files=_preds([_p()])),
    Case("pred-match-by-file-name-nothing", [*PRED, "--match-by", "file_name"], 1,
         ("p.json", "file_name", "['a.jpg', 'b.jpg']", "rgb/000001.png"), files=_preds([_f("a.jpg"), _f("b.jpg")])),
    Case("pred-match-by-file-name-ambiguous", [*PRED, "--match-by", "file_name"], 1,
         ("p.json", "[0].file_name", "matches several images", "sub/000001.png"), files=_same_base_name),
    Case("pred-match-by-bad-choice", [*PRED, "--match-by", "name"], 2, ("--match-by",), files=_preds([_p()])),
    Case("pred-match-by-without-a-file", [*EVAL, "--match-by", "file_name"], 2, ("--match-by", "predictions file")),
    Case("pred-image-id-file-names", PRED, 1, ("[0].image_id", "--match-by file_name"),
         files=_preds([_p(image_id="rgb/000001.png")])),
    Case("pred-ids-of-another-dataset", PRED, 1, ("p.json", "image_id", "[1001, 1002]", "another dataset",
                                                  "--match-by file_name"),
         files=_preds([_p(image_id=1001, file_name="rgb/000001.png"), _p(image_id=1002)])),
    Case("pred-ids-of-other-splits", [*PRED[:5], "val", *PRED[6:]], 1, ("other splits", "['train']", "--split"),
         files=_preds([_p(image_id=1)])),
    Case("pred-unknown-category-counted", [*PRED, "--classes", "1=fruit,4=-"], 0,
         ("left out by category: 4 (1 record), 77 (2 records, unknown)",
                                                    "unknown categories: 1", "--classes"),
         files=_preds([_p(), _p(category_id=4), _p(category_id=77), _p(category_id=77)])),
    Case("pred-masks-match-by-file-name", [*POS, "--match-by", "file_name"], 0,
         ("predictions file: 1 records", "file names the dataset does not have: 0"),
         files=_preds([_f("000001.png", bbox=(0, 0, 5, 5))])),
    Case("pred-position-nothing-matched", POS, 0, ("predictions file: 1 records", "1 unmatched"),
         files=_preds([_p(bbox=(0, 0, 5, 5))])),
    Case("pred-approach-unknown-ids-printed", [*EVAL, "--masks", "{tmp}/p.json"], 0,
         ("ids the dataset does not have: 1 (e.g. [99])",), files=_preds([_p(), _p(image_id=99)])),
    # ---- a dataset without labels: every evaluate command refuses it, naming the file and the way on
    Case("unlabelled-approach", EVAL, 1, NO_LABELS, edit=_unlabelled),
    Case("unlabelled-position-model", [*POS[:7], "cr-threshold", *POS[8:]], 1, NO_LABELS, edit=_unlabelled),
    Case("unlabelled-pose-file", [*POS[:1], "pose", *POS[2:]], 1, NO_LABELS, edit=_unlabelled,
         files=_preds([_p()])),
    Case("unlabelled-segmentation-model", ["evaluate", "segmentation", *PRED[2:5], "all", "--model", "cr-threshold",
                                           *PRED[8:]], 1, NO_LABELS, edit=_unlabelled),
    Case("unlabelled-detection-file", PRED, 1, NO_LABELS, edit=_unlabelled, files=_preds([_p()])),
    # ---- an unknown model is a usage error by either option, naming it and the known models
    Case("model-unknown", ["evaluate", "detection", *PRED[2:6], "--model", "detr", *PRED[8:]], 2,
         ("--model", "unknown model 'detr'", "cr-threshold, faster-rcnn")),
    Case("masks-unknown-model-lists-known", [*EVAL, "--masks", "detr"], 2,
         ("--masks", "unknown model 'detr'", "cr-threshold, faster-rcnn")),
    # ---- --allow-outside after the subcommand; path typos are not unknown cards
    Case("file-name-link-out-allowed-after", [*INFO, "--allow-outside"], 0, ("images: 2",),
         files=lambda ds, tmp: _link_out(ds, tmp)),
    Case("eval-allow-outside-after", [*EVAL, "--allow-outside"], 0, ("approach",),
         files=lambda ds, tmp: _link_out(ds, tmp)),
    Case("data-path-typo", ["dataset", "info", "{tmp}/dss"], 1, ("no such folder: ", "did you mean", "/ds?")),
    Case("data-annotations-file", ["dataset", "info", "{ds}/annotations.json"], 1,
         ("is a file", "give the folder that holds it")),
    Case("data-json-file", ["dataset", "info", "{tmp}/p.json"], 1, ("is a JSON file", "dataset import coco"),
         files=_preds([_p()])),
    Case("data-card-typo", ["dataset", "info", "tomato-synht-v1"], 1,
         ("no dataset card named 'tomato-synht-v1'", "did you mean the card tomato-synth-v1")),
]

def tree(root: Path, skip: Path | None = None) -> dict[str, str]:
    """relative path -> sha256 of the content (or the link target) of everything below root, skip excluded."""
    out = {}
    for p in sorted(root.rglob("*")):
        if skip is not None and (p == skip or skip in p.parents):
            continue
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "link:" + str(p.readlink())
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny") / "ds"
    write_tiny_dataset(root)
    return root


def test_the_corpus_is_large_and_named_uniquely():
    assert len(CASES) >= 100 and len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input(case: Case, tiny, tmp_path, monkeypatch):
    monkeypatch.setenv("TOMATOVISION_CACHE", str(tmp_path.parent / f"{tmp_path.name}-cache"))
    ds = tmp_path / "ds"
    shutil.copytree(tiny, ds)
    if case.edit is not None:
        doc = json.loads((ds / ANN).read_text())
        case.edit(doc)
        (ds / ANN).write_text(json.dumps(doc))
    if case.files is not None:
        case.files(ds, tmp_path)
    for k, v in (case.env or {}).items():
        monkeypatch.setenv(k, v.format(tmp=tmp_path))
    out = tmp_path / "out"
    before = tree(tmp_path, skip=None if case.out_may_exist else out)
    args = [a.format(ds=ds, out=out, tmp=tmp_path) for a in case.args]
    r = CliRunner().invoke(main, args)
    assert r.exception is None or isinstance(r.exception, SystemExit), f"traceback: {r.exception!r}\n{r.output}"
    assert r.exit_code == case.code, r.output
    for w in case.words:
        assert w in r.output, f"{w!r} not in: {r.output}"
    after = tree(tmp_path)
    changed = {k for k in before if before[k] != after.get(k)}
    new = {k for k in after if k not in before}
    # only a successful command may write, and only under the paths it was given as --out
    outs = [Path(args[i + 1]) for i, a in enumerate(args[:-1]) if a == "--out"] if case.code == 0 else []
    allowed = {k for k in changed | new for o in outs if (tmp_path / k) == o or o in (tmp_path / k).parents}
    assert not (changed - allowed), f"inputs changed: {sorted(changed - allowed)}"
    assert not (new - allowed), f"files appeared outside --out: {sorted(new - allowed)[:5]}"
