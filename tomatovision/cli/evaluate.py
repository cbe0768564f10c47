"""``tomatovision evaluate ...``"""
from __future__ import annotations

import click


@click.group()
def evaluate() -> None:
    """Score estimators and models against the labels."""
