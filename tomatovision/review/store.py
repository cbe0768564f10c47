"""Human labels in ``annotations.json``: atomic writes, one backup per session, an undo stack, refusal of stale writes.

A person's judgement of a fruit is stored beside the geometry label, never in it::

    annotations[k].human_label = {"source": "human", "approach": "left"|"front"|"right"|"blocked"|null,
                                  "category": "I"|"II"|"III"|null, "ripeness": "green"|"orange"|"red"|null,
                                  "labeller": "...", "time": "2025-01-31T12:00:00Z"}

``tomatovision.data.load`` ignores the key (it reads ``fruit_3d`` and ``attributes`` only), so ``fruit_3d`` (the
label computed from the 3-D scene) is never overwritten and a dataset's fingerprint (``labels_sha256``) does not
move when people label it; ``annotations_sha256`` does (the file's bytes changed).

Writes (:meth:`LabelStore.set_label`, :meth:`LabelStore.undo`) go to a temporary file in the dataset folder, which
is fsynced and renamed over ``annotations.json`` (``os.replace``); before the first write of a session the file is
copied to ``annotations.json.bak``. The store remembers the sha256 of the bytes it read (or last wrote); a write
when the file on disk has other bytes (another tool, another review server) raises :class:`StaleFile` and
writes nothing.

Fruits accepted from predictions (:meth:`LabelStore.add_fruit`) are new annotations; rejected predictions are
recorded under ``info.review.rejected`` (:meth:`LabelStore.reject`); both are undone like a label change.
"""
from __future__ import annotations

import getpass
import hashlib
import json
import os
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..labels import APPROACH_LABELS, CATEGORIES
from ..outputs import write_atomic

HUMAN_KEY = "human_label"
RIPENESS = ("green", "orange", "red")
FIELDS = {"approach": APPROACH_LABELS, "category": CATEGORIES, "ripeness": RIPENESS}
BACKUP_SUFFIX = ".bak"


class StaleFile(RuntimeError):
    """annotations.json changed on disk (or the client's version is old) since the store read it."""


class NotFound(KeyError):
    """No fruit annotation with that id (in that image)."""


class NothingToUndo(RuntimeError):
    """The undo stack is empty."""


def sha256_bytes(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def default_labeller() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no user name in the environment (containers)
        return "unknown"


def now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def human_labels(doc: dict) -> dict[int, dict]:
    """{annotation id: human_label} of a COCO dict (for scripts that compare people with the 3-D labels)."""
    return {a["id"]: a[HUMAN_KEY] for a in doc.get("annotations", []) if isinstance(a, dict) and a.get(HUMAN_KEY)}


@dataclass
class Change:
    """One write, for the undo stack. kind "label": the annotation's human_label before and after it (None: it
    had none); "accept": ``after`` is the added annotation; "reject": ``after`` is the rejection record."""

    image_id: int
    ann_id: int | None
    before: dict | None
    after: dict | None
    kind: str = "label"


def rejected_list(doc: dict, path=None) -> list[dict]:
    """``info.review.rejected`` of a COCO dict (the predictions a person rejected); DatasetError when malformed."""
    from ..data.errors import DatasetError

    rej = ((doc.get("info") or {}).get("review") or {}).get("rejected", [])
    if not isinstance(rej, list) or not all(isinstance(r, dict) and isinstance(r.get("image_id"), int)
                                            and isinstance(r.get("key"), str) for r in rej):
        raise DatasetError(path, "info.review.rejected", "must be a list of {image_id: int, key: str, ...}")
    return rej


class LabelStore:
    """The raw annotations.json (not the loader's validated copy) and the human labels written into it."""

    def __init__(self, annotations_path: str | Path, fruit_category_ids: set[int], labeller: str | None = None):
        self.path = Path(annotations_path)
        self.backup_path = self.path.with_name(self.path.name + BACKUP_SUFFIX)
        self.fruit_category_ids = set(fruit_category_ids)
        self.labeller = labeller or default_labeller()
        self.backup_made = False
        self.undo_stack: list[Change] = []
        self._lock = threading.RLock()
        self.reload()

    # --- reading ------------------------------------------------------------------------------------------
    def reload(self) -> None:
        """Read the file again (after a refused write); the undo stack refers to the old state and is dropped."""
        with self._lock:
            data = self.path.read_bytes()
            self.doc = json.loads(data)
            self.sha256 = sha256_bytes(data)
            self.mtime_ns = self.path.stat().st_mtime_ns
            self._indent = 2 if data[:2] in (b"{\n", b"[\n") else None
            self._by_id = {a["id"]: a for a in self.doc.get("annotations", [])
                           if isinstance(a, dict) and isinstance(a.get("id"), int)}
            rejected_list(self.doc, self.path)
            self.undo_stack.clear()

    @property
    def writable(self) -> bool:
        return os.access(self.path.parent, os.W_OK) and os.access(self.path, os.W_OK)

    def disk_sha256(self) -> str:
        return sha256_bytes(self.path.read_bytes())

    def changed_on_disk(self) -> bool:
        """Whether the file's bytes differ from those read or last written (hashed: an mtime misses an edit
        within the file system's time resolution, and a touch alone changes nothing)."""
        try:
            return self.disk_sha256() != self.sha256
        except FileNotFoundError:
            return True

    def label(self, ann_id: int) -> dict | None:
        a = self._by_id.get(ann_id)
        return None if a is None else a.get(HUMAN_KEY)

    def fruit(self, image_id: int, ann_id: int) -> dict:
        a = self._by_id.get(ann_id)
        if a is None or a.get("image_id") != image_id or a.get("category_id") not in self.fruit_category_ids:
            raise NotFound(f"image {image_id} has no fruit annotation with id {ann_id}")
        return a

    def accepted_keys(self, image_id: int) -> dict[str, int]:
        """{prediction key: annotation id} of the fruits of an image accepted from predictions."""
        return {a["prediction"]["key"]: a["id"] for a in self._by_id.values()
                if a.get("image_id") == image_id and isinstance(a.get("prediction"), dict)
                and isinstance(a["prediction"].get("key"), str)}

    def rejected_keys(self, image_id: int) -> set[str]:
        return {r["key"] for r in rejected_list(self.doc, self.path) if r["image_id"] == image_id}

    def next_id(self) -> int:
        return max((i for i in self._by_id if isinstance(i, int)), default=0) + 1

    # --- writing ------------------------------------------------------------------------------------------
    def add_fruit(self, ann: dict, version: str | None = None) -> dict:
        """Append a fruit annotation (accepted from a prediction; its id is assigned here); the annotation."""
        with self._lock:
            self._check_fresh(version)
            ann = {"id": self.next_id(), **ann}
            anns = self.doc.setdefault("annotations", [])

            def revert():
                anns.remove(ann)
                self._by_id.pop(ann["id"], None)
            anns.append(ann)
            self._by_id[ann["id"]] = ann
            self._commit(revert)
            self.undo_stack.append(Change(ann["image_id"], ann["id"], None, ann, "accept"))
            return ann

    def reject(self, record: dict, version: str | None = None) -> dict:
        """Record a rejected prediction (``{image_id, key, ...}``) under ``info.review.rejected``."""
        with self._lock:
            self._check_fresh(version)
            record = {**record, "labeller": self.labeller, "time": now_iso()}
            rej, made, drop = self._rejected_for_write()
            rej.append(record)
            self._commit(lambda: (rej.remove(record), drop()))
            self.undo_stack.append(Change(record["image_id"], None, {"made": made}, record, "reject"))
            return record

    def _rejected_for_write(self):
        """(info.review.rejected, the containers made for it here, a function removing them again)."""
        made = []
        if not isinstance(self.doc.get("info"), dict):
            self.doc["info"] = {}
            made.append((self.doc, "info"))
        info = self.doc["info"]
        if not isinstance(info.get("review"), dict):
            info["review"] = {}
            made.append((info, "review"))
        if "rejected" not in info["review"]:
            info["review"]["rejected"] = []
            made.append((info["review"], "rejected"))

        def drop():
            for d, k in reversed(made):
                d.pop(k, None)
        return info["review"]["rejected"], [k for _, k in made], drop

    def set_label(self, image_id: int, ann_id: int, values: dict, version: str | None = None,
                  labeller: str | None = None) -> dict:
        """Set some of approach / category / ripeness of one fruit (None clears a field); the new human_label.

        ``version``: the sha256 the client last saw; another one means another tab wrote since (StaleFile)."""
        for k, v in values.items():
            if k not in FIELDS:
                raise ValueError(f"unknown field {k!r}; fields: {sorted(FIELDS)}")
            if v is not None and v not in FIELDS[k]:
                raise ValueError(f"{k} must be one of {list(FIELDS[k])} (or null), got {v!r}")
        with self._lock:
            a = self.fruit(image_id, ann_id)
            self._check_fresh(version)
            before = a.get(HUMAN_KEY)
            after = {"source": "human", **{k: None for k in FIELDS}, **(before or {}), **values,
                     "labeller": labeller or self.labeller, "time": now_iso()}
            self._write(a, after)
            self.undo_stack.append(Change(image_id, ann_id, before, after))
            return after

    def undo(self, version: str | None = None) -> Change:
        """Put the last changed fruit's human_label back as it was (removing it if it had none)."""
        with self._lock:
            if not self.undo_stack:
                raise NothingToUndo("nothing to undo in this session")
            self._check_fresh(version)
            ch = self.undo_stack[-1]
            if ch.kind == "accept":
                self._undo_accept(ch.after)
            elif ch.kind == "reject":
                self._undo_reject(ch.after, ch.before["made"])
            else:
                self._write(self._by_id[ch.ann_id], ch.before)
            self.undo_stack.pop()
            return ch

    def _undo_accept(self, ann: dict) -> None:
        anns = self.doc["annotations"]
        k = next(i for i, a in enumerate(anns) if a is ann)
        anns.pop(k)
        self._by_id.pop(ann["id"], None)

        def revert():
            anns.insert(k, ann)
            self._by_id[ann["id"]] = ann
        self._commit(revert)

    def _undo_reject(self, record: dict, made: list[str]) -> None:
        info = self.doc["info"]
        rej = info["review"]["rejected"]
        k = next(i for i, r in enumerate(rej) if r is record)
        rej.pop(k)
        saved = {"info": self.doc["info"], "review": info["review"], "rejected": rej}
        if not rej:  # the containers the rejection made go again (the file comes back byte for byte)
            for d, key in (((info["review"], "rejected"), (info, "review"), (self.doc, "info"))):
                if key in made and not (key != "rejected" and d[key]):
                    d.pop(key)

        def revert():
            self.doc["info"] = saved["info"]
            info["review"] = saved["review"]
            saved["review"]["rejected"] = rej
            rej.insert(k, record)
        self._commit(revert)

    def check_fresh(self, version: str | None) -> None:
        """StaleFile when the client's version is old or the file changed on disk."""
        self._check_fresh(version)

    def _check_fresh(self, version: str | None) -> None:
        if version is not None and version != self.sha256:
            raise StaleFile("annotations.json was saved from another page since this one loaded it; "
                            "reload to see the current labels")
        if self.changed_on_disk():
            raise StaleFile(f"{self.path} changed on disk since the review server read it (another tool or "
                            "another review server wrote it); nothing was written; reload to see its current labels")

    def _write(self, ann: dict, label: dict | None) -> None:
        old = ann.get(HUMAN_KEY, _MISSING)
        if label is None:
            ann.pop(HUMAN_KEY, None)
        else:
            ann[HUMAN_KEY] = label

        def revert():
            if old is _MISSING:
                ann.pop(HUMAN_KEY, None)
            else:
                ann[HUMAN_KEY] = old
        self._commit(revert)

    def _commit(self, revert) -> None:
        """Write the (already changed) document atomically; on failure ``revert()`` puts the memory copy back
        to the file on disk, which was not replaced."""
        try:
            data = json.dumps(self.doc, separators=(",", ":") if self._indent is None else None,
                              indent=self._indent).encode("utf-8")
            if not self.backup_made:
                self._backup()
            write_atomic(self.path, data)
        except BaseException:
            revert()
            raise
        self.sha256 = sha256_bytes(data)
        self.mtime_ns = self.path.stat().st_mtime_ns

    def _backup(self) -> None:
        fd, tmp = tempfile.mkstemp(prefix=f".{self.backup_path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        try:
            shutil.copy2(self.path, tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, self.backup_path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self.backup_made = True


_MISSING = object()
