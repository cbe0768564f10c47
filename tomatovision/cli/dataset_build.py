"""``tomatovision dataset build|verify|fingerprint|path`` (dataset cards and their fingerprints)."""
from __future__ import annotations

import sys
from pathlib import Path

import click

WHAT_TO_DO = """\
what to do:
  - a stale copy built by an older generator: rebuild it with 'tomatovision dataset build {card} --force';
  - another environment: {env};
  - the generator was changed on purpose: rebuild, check the figures, then write the card's new fingerprint with
    'tomatovision dataset fingerprint {card} --write' and commit it with the change;
  - otherwise this machine computes a different benchmark: report the output of 'tomatovision dataset verify {card}'
    (it names what differs and by how much)."""


def _env_hint() -> str:
    from ..environment import lock_record

    lock = lock_record()
    if lock.get("matches_lock", True):
        return "the installed packages match requirements/lock.txt, so not this"
    return (f"{len(lock['differs'])} installed packages differ from requirements/lock.txt "
            f"({', '.join(lock['differs'][:3])}...): run 'make install'")


def _user_error(fn, *args, **kw):
    from ..data import DatasetError

    try:
        return fn(*args, **kw)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None


def _reference(card_or_dir: str, against: str | None) -> tuple[Path, Path | str, str | None]:
    """(dataset folder, reference, card name) for ``verify``."""
    from ..data.cards import card_path, fingerprint_path, resolve

    root = resolve(card_or_dir)
    if against:
        return root, against, None
    from ..data.provenance import card_of

    card = card_or_dir if not Path(card_or_dir).is_dir() else card_of(root)
    if not card:
        raise click.UsageError(f"{root} was not built from a dataset card (annotations.json info.card): give the "
                               f"reference with --against FINGERPRINT|DIR")
    card_path(card)
    ref = fingerprint_path(card)
    if not ref.is_file():
        raise click.ClickException(f"{ref}: the card {card!r} has no fingerprint; write one with "
                                   f"'tomatovision dataset fingerprint {card} --write'")
    return root, ref, card


@click.command("build")
@click.argument("card")
@click.option("--force", is_flag=True, help="Rebuild even if a built copy exists.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def build(card: str, force: bool, progress: bool) -> None:
    """Build a dataset card into the cache and verify it against the card's fingerprint."""
    from ..data.cards import fingerprint_path, read_card
    from ..synth.cards import build_card
    from ..data.provenance import verify_cached

    import warnings

    spec = _user_error(read_card, card)
    with warnings.catch_warnings(record=True) as caught:  # the generator's z-range warning, said plainly
        warnings.filterwarnings("always", message="z_range starts at")
        path, built = _user_error(build_card, card, force=force, progress=progress)
    for w in caught:
        if "z_range" in str(w.message):
            click.echo(f"warning: {w.message}", err=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    click.echo(f"{card}: {path} ({'built' if built else 'already built; --force rebuilds'})")
    if "source" in spec:  # real photos: verified by their bytes, not by a fingerprint
        click.echo(f"{card}: real photos; every file's sha256 was checked against its split file when built")
        return
    ref = fingerprint_path(card)
    if not ref.is_file():
        click.echo(f"{card}: no fingerprint ({ref}); not verified. Write one with "
                   f"'tomatovision dataset fingerprint {card} --write'")
        return
    v = _user_error(verify_cached, path, ref, card)
    for c in v["checks"]:
        click.echo(f"  {c['name']}: {c['summary']}" + ("" if c["ok"] else "  [BEYOND TOLERANCE]"))
        for d in ([] if c["ok"] else c["details"][:8]):
            click.echo(f"      {d}")
    if v["ok"]:
        click.echo(f"{card}: matches its fingerprint within tolerance ({ref.name})")
        return
    click.echo(f"error: {path} does not match the fingerprint of card {card!r} ({ref}) beyond tolerance in: "
               f"{', '.join(c['name'] for c in v['checks'] if not c['ok'])}", err=True)
    click.echo(WHAT_TO_DO.format(card=card, env=_env_hint()), err=True)
    sys.exit(1)


@click.command("verify")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--against", "against", default=None, metavar="FINGERPRINT|DIR",
              help="Reference: a fingerprint file, or another built copy (then compared pixel by pixel too) "
                   "[default: the fingerprint of the dataset's card].")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def verify_cmd(dataset_arg: str, against: str | None, as_json: bool) -> None:
    """Compare a built dataset with its card's fingerprint: labels exactly, geometry, masks, RGB and depth
    within tolerance (docs/format.md). Exit 1 beyond tolerance."""
    import json

    from ..data.fingerprint import verify

    root, ref, card = _user_error(_reference, dataset_arg, against)
    v = _user_error(verify, root, ref, name=card or str(root))
    click.echo(json.dumps(v.to_dict(), indent=2) if as_json else str(v))
    if not v.ok:
        if card and not as_json:
            click.echo(WHAT_TO_DO.format(card=card, env=_env_hint()), err=True)
        sys.exit(1)


@click.command("fingerprint")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write the fingerprint here (.json or .json.gz).")
@click.option("--write", is_flag=True, help="Write it as the card's reference fingerprint (datasets/).")
def fingerprint_cmd(dataset_arg: str, out: str | None, write: bool) -> None:
    """Compute a built dataset's fingerprint (what 'verify' compares)."""
    from ..data.cards import fingerprint_path, resolve
    from ..data.fingerprint import fingerprint, write_fingerprint

    if bool(out) == write:
        raise click.UsageError("give exactly one of --out FILE and --write")
    if write and Path(dataset_arg).is_dir():
        raise click.UsageError("--write needs a card name (it writes that card's fingerprint)")
    root = _user_error(resolve, dataset_arg)
    dst = fingerprint_path(dataset_arg) if write else Path(out)
    if not write and dst.exists():
        raise click.ClickException(f"{dst} exists; refusing to overwrite it")
    fp = _user_error(fingerprint, root)
    write_fingerprint(fp, dst)
    c = fp["counts"]
    click.echo(f"wrote {dst} ({c['images']} images, {c['instances']} instances, {c['fruit_labels']} fruit labels; "
               f"labels sha256 {fp['labels_sha256'][:12]})")


@click.command("path")
@click.argument("card")
def path(card: str) -> None:
    """Print where a card's dataset is (or will be) built."""
    from ..data.cards import built_path

    click.echo(str(_user_error(built_path, card)))  # an unknown card: the error, not a traceback


__all__ = ["build", "fingerprint_cmd", "path", "verify_cmd"]
