"""What a metrics.json records of its dataset: digests, the card it was built from and whether it matches the
card's fingerprint (verifications are cached under the dataset cache, keyed by the files they read)."""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from ..paths import file_sha256 as sha256
from .cards import cache_dir, card_path, fingerprint_path
from .errors import DatasetError
from .schema import ANNOTATIONS


def _info(root: Path, dataset=None) -> dict:
    """annotations.json's ``info`` (the loaded dataset's when given: not read again); {} when unreadable."""
    if dataset is not None:
        info = dataset.doc.get("info", {})
    else:
        try:
            info = json.loads((root / ANNOTATIONS).read_text()).get("info", {})
        except (OSError, ValueError, AttributeError):
            return {}
    return info if isinstance(info, dict) else {}


def card_of(root: Path, dataset=None) -> str | None:
    card = _info(root, dataset).get("card")
    return card if isinstance(card, str) else None


def _files_key(root: Path, annotations_sha256: str, reference_sha256: str) -> str:
    """A digest of what a verification read: annotations.json, the image files' sizes and times, the reference."""
    h = hashlib.sha256()
    h.update(annotations_sha256.encode())
    h.update(reference_sha256.encode())
    for sub in ("rgb", "depth"):
        d = root / sub
        if d.is_dir():
            for e in sorted(os.scandir(d), key=lambda e: e.name):
                st = e.stat()
                h.update(f"{sub}/{e.name}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()


def verify_cached(root: Path, reference: Path, name: str | None = None,
                  annotations_sha256: str | None = None) -> dict:
    """``fingerprint.verify(root, reference).to_dict()`` plus the reference's ``fingerprint_sha256``, reused
    while none of the files it read changed."""
    from .fingerprint import verify

    ref_sha = sha256(reference)
    key = _files_key(root, annotations_sha256 or sha256(root / ANNOTATIONS), ref_sha)
    cached = cache_dir() / ".verify" / f"{key}.json"
    if cached.is_file():
        try:
            return json.loads(cached.read_text())
        except ValueError:
            pass
    v = {**verify(root, reference, name=name).to_dict(), "fingerprint_sha256": ref_sha}
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_name(f".{cached.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(v))
        os.replace(tmp, cached)
    except OSError:  # a read-only cache only costs the next run the verification again
        pass
    return v


def dataset_provenance(root: str | Path, name: str | None = None, warn: bool = True, dataset=None) -> dict:
    """The dataset's record for metrics.json: path, annotations sha256, labels sha256, its card and whether it
    matches the card's fingerprint (``card_match``: True, False, or None when there is no card to match).
    ``dataset``: the folder's Dataset when the caller has loaded it (it is not read again)."""
    from .fingerprint import fingerprint

    root = Path(root)
    info = _info(root, dataset)
    card = info.get("card") if isinstance(info.get("card"), str) else None
    rec: dict = {"name": name or root.name, "path": str(root.resolve()),
                 "annotations_sha256": sha256(root / ANNOTATIONS), "card": card, "card_match": None,
                 "generator": info.get("generator")}
    ref = None
    if rec["card"]:
        try:
            card_path(rec["card"])
            ref = fingerprint_path(rec["card"])
        except DatasetError:
            rec["verify"] = f"card {rec['card']!r} not found"
    if ref is not None and ref.is_file():
        v = verify_cached(root, ref, rec["card"], rec["annotations_sha256"])
        rec.update(card_match=v["ok"], labels_sha256=v["labels_sha256"], fingerprint_file=str(ref),
                   fingerprint_sha256=v.get("fingerprint_sha256") or sha256(ref),
                   verify="; ".join(f"{c['name']}: {c['summary']}" for c in v["checks"]))
    else:
        if ref is not None:
            rec["verify"] = f"card {rec['card']!r} has no fingerprint file ({ref})"
        rec["labels_sha256"] = fingerprint(root, frames=False, dataset=dataset)["labels_sha256"]
    if warn and rec["card_match"] is False:
        print(f"warning: {root} does not match the fingerprint of its card {rec['card']!r}: its figures are not "
              f"the benchmark's; run 'tomatovision dataset verify {root}' to see what differs", file=sys.stderr)
    return rec


def provenance(root: str | Path, name: str | None = None, dataset=None) -> dict:
    """``{"dataset": dataset_provenance(...), "environment": environment_record()}`` for a metrics.json."""
    from ..environment import environment_record

    return {"dataset": dataset_provenance(root, name, dataset=dataset), "environment": environment_record()}
