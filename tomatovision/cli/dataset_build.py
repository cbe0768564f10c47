"""``tomatovision dataset build|path`` (dataset cards)."""
from __future__ import annotations

import sys

import click


@click.command("build")
@click.argument("card")
@click.option("--force", is_flag=True, help="Rebuild even if a built copy exists.")
def build(card: str, force: bool) -> None:
    """Build a dataset card into the cache and check its sha256."""
    from ..data.cards import build_card

    path, digest, expected = build_card(card, force=force)
    if expected and digest != expected:
        click.echo(f"error: {path}/annotations.json sha256 {digest} differs from the card's {expected}", err=True)
        sys.exit(1)
    click.echo(f"{card}: {path} (sha256 {digest}{' ok' if expected else ', no expected value in card'})")


@click.command("path")
@click.argument("card")
def path(card: str) -> None:
    """Print where a card's dataset is (or will be) built."""
    from ..data.cards import built_path

    click.echo(str(built_path(card)))


__all__ = ["build", "path"]
