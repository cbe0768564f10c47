"""docs/evaluation.md "Write your own evaluator": the example runs as written, gives the counts a direct loop
over the frames gives, merges as the engines' chunks do, and refuses a dataset it cannot score."""
import re

import pytest

from tomatovision.engine.options import EngineOptions, MaskSource
from tomatovision.paths import REPO


def _example() -> dict:
    text = (REPO / "docs" / "evaluation.md").read_text()
    m = re.search(r"<!-- example: own-evaluator -->\n```python\n(.*?)```", text, re.S)
    assert m, "docs/evaluation.md lost its own-evaluator example"
    ns: dict = {}
    exec(compile(m.group(1), "docs/evaluation.md", "exec"), ns)
    return ns


def test_the_documented_evaluator_counts_what_a_loop_counts(tiny_dataset):
    from tomatovision.data import load
    from tomatovision.matching import gt_masks

    ns = _example()
    ds = tiny_dataset()
    res = ns["fruit_recall"](ds.root, "gt")
    n = sum(len(s.fruits) for s in load(ds.root))
    assert res.metrics["fruits"] == res.metrics["matched"] == n > 0 and res.metrics["frames"] == 2
    assert all(v == 1.0 for v in res.metrics["by_category"].values()) and "matched" in str(res)
    assert all(gt_masks(s.instances).fruit(f.fruit_id).matched for s in load(ds.root) for f in s.fruits)


def test_the_documented_evaluator_merges_as_the_workers_do(tiny_dataset):
    """Two copies fed the frames in order and merged (what every engine does with its chunks) give the serial
    figures; the workers themselves need the class importable by name, as a user's own module is."""
    from tomatovision.data import load
    from tomatovision.matching import gt_masks

    ns = _example()
    ds = tiny_dataset()
    src = MaskSource("gt")
    serial = ns["fruit_recall"](ds.root, src, EngineOptions(workers=1)).metrics
    samples = list(load(ds.root))
    a, b = ns["FruitRecall"](), ns["FruitRecall"]()
    for ev, part in ((a, samples[:1]), (b, samples[1:])):
        for s in part:
            ev.process(s, gt_masks(s.instances))
    a.merge(b)
    a.context = {"dataset": "tiny", "split": "all"}
    merged = a.result().metrics
    assert {k: merged[k] for k in ("frames", "fruits", "matched", "by_category")} == \
        {k: serial[k] for k in ("frames", "fruits", "matched", "by_category")}


def test_the_documented_evaluator_refuses_what_it_cannot_score(tmp_path, tiny_dataset):
    import json

    ns = _example()
    ds = tiny_dataset()
    doc = json.loads(ds.annotations.read_text())
    for a in doc["annotations"]:
        a.pop("fruit_3d", None)
    ds.annotations.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="no fruit has a 3-D label"):
        ns["fruit_recall"](ds.root, "gt")
