"""``tomatovision dataset build|path|info|show``"""
from __future__ import annotations

import click


@click.group()
def dataset() -> None:
    """Build, locate, summarise and draw datasets."""
