"""``tomatovision synth``"""
from __future__ import annotations

import click


@click.command()
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output dataset folder.")
@click.option("--frames", default=100, show_default=True, type=click.IntRange(1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--camera", default="d405", show_default=True, type=click.Choice(["d405", "d435", "ideal"]))
@click.option("--workers", default=None, type=click.IntRange(1), help="Processes (default: CPU count, max 4).")
@click.option("--noise-scale", default=1.0, show_default=True, type=click.FloatRange(0, 100),
              help="Multiplies the depth RMS (0 = exact depth).")
def synth(out: str, frames: int, seed: int, camera: str, workers: int | None, noise_scale: float) -> None:
    """Generate a procedural RGB-D greenhouse dataset with exact labels."""
    from ..synth.generator import generate

    import math

    from ..outputs import OutputError

    if not math.isfinite(noise_scale):
        raise click.BadParameter(f"{noise_scale!r} is not a finite number", param_hint="--noise-scale")
    try:
        path = generate(out, frames, seed, camera, workers=workers, noise_scale=noise_scale)
    except OutputError as e:  # a non-empty or unwritable --out: checked before any frame is made
        raise click.UsageError(str(e)) from None
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"wrote {frames} frames to {path.parent}")
