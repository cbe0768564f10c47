"""``tomatovision synth``"""
from __future__ import annotations

import click


@click.command()
def synth() -> None:
    """Generate a procedural RGB-D greenhouse dataset."""
