"""``tomatovision synth``"""
from __future__ import annotations

import click


@click.command()
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output dataset folder.")
@click.option("--frames", default=100, show_default=True, type=click.IntRange(1), help="Frames to generate.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed: the same seed, the same data.")
@click.option("--camera", default="d405", show_default=True, type=click.Choice(["d405", "d435", "ideal"]),
              help="Camera model: intrinsics, depth step and noise, minimum range (ideal: exact depth).")
@click.option("--workers", default=None, type=click.IntRange(1), help="Processes (default: CPU count, max 4).")
@click.option("--noise-scale", default=1.0, show_default=True, type=click.FloatRange(0, 100),
              help="Multiplies the depth RMS (0 = exact depth).")
@click.option("--z-range", nargs=2, type=float, default=(0.15, 0.8), show_default=True, metavar="NEAR FAR",
              help="Fruit distances in metres; warns when NEAR is inside the camera's minimum depth range.")
@click.option("--ee-radius", default=0.040, show_default=True, type=click.FloatRange(0.005, 0.2),
              help="End-effector radius (m) of the approach-label sweep (recorded as info.label_protocol).")
@click.option("--sweep-length", default=0.25, show_default=True, type=click.FloatRange(0.02, 2.0),
              help="How far before the fruit (m) the approach-label sweep starts.")
def synth(out: str, frames: int, seed: int, camera: str, workers: int | None, noise_scale: float,
          z_range: tuple[float, float], ee_radius: float, sweep_length: float) -> None:
    """Generate a procedural RGB-D greenhouse dataset with exact labels."""
    from ..synth.generator import check_z_range, generate

    import math
    import warnings

    from ..outputs import OutputError

    if not math.isfinite(noise_scale):
        raise click.BadParameter(f"{noise_scale!r} is not a finite number", param_hint="--noise-scale")
    try:
        with warnings.catch_warnings(record=True) as caught:  # said before the frames are made
            warnings.simplefilter("always")
            check_z_range(z_range, camera)
        for w in caught:
            click.echo(f"warning: {w.message}", err=True)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="z_range starts at")
            path = generate(out, frames, seed, camera, workers=workers, noise_scale=noise_scale, z_range=z_range,
                            label_protocol={"ee_radius_m": ee_radius, "sweep_length_m": sweep_length})
    except OutputError as e:  # a non-empty or unwritable --out: checked before any frame is made
        raise click.UsageError(str(e)) from None
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"wrote {frames} frames to {path.parent}")
