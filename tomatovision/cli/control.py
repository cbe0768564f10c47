"""``tomatovision evaluate control``: simulate the arm controllers and grasp procedures of the two papers."""
from __future__ import annotations

import click

from .options import engine_options

CONTROLLER_CHOICES = ("pbvs", "ibvs", "ibvs-fuzzy", "hvsc", "hvsc-fuzzy", "l1va", "l2va", "b2va")


@click.command("control")
@click.option("--controller", type=click.Choice(CONTROLLER_CHOICES), required=True,
              help="Harvesting controller (first paper) or grasp procedure (second paper).")
@click.option("--trials", type=click.IntRange(min=1), default=60, show_default=True, help="Number of trials.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the trials (scenes, noise).")
@click.option("--mode", type=click.Choice(("fast", "render")), default="fast", show_default=True,
              help="fast: project the ground truth through the camera and noise model; render: ray-cast every frame.")
@click.option("--perception", type=click.Choice(("estimators", "oracle")), default="estimators", show_default=True,
              help="estimators: features from tomatovision.estimators; oracle: ground-truth features.")
@click.option("--set", "set_name", type=click.Choice(("growth-angle", "grasp")), default=None,
              help="Scenario set (default: growth-angle for pbvs/ibvs/hvsc, grasp for l1va/l2va/b2va).")
@click.option("--noise-scale", type=click.FloatRange(min=0.0), default=1.0, show_default=True,
              help="Multiplier of the depth camera's RMS noise.")
@click.option("--handeye-error-deg", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="Rotation error of the believed hand-eye calibration.")
@click.option("--position-method", type=click.Choice(("bbox-mean", "cap-mean", "sphere-lsq", "sphere-ransac")),
              default=None, help="Centre estimator (default: cap-mean for harvesting, bbox-mean for grasping).")
@click.option("--model", default=None, help="Segmentation model name (tomatovision.models.get(NAME)); render mode.")
@click.option("--sweep", "sweeps", type=click.Choice(("noise", "distance", "handeye")), multiple=True,
              help="Also sweep success rate against depth-noise level, start distance and/or hand-eye error.")
@click.option("--sweep-trials", type=click.IntRange(min=1), default=None, help="Trials per sweep point.")
@click.option("--keep-path-occluders", is_flag=True,
              help="growth-angle set: keep leaves and fruits that come between camera and target on the way.")
@click.option("--conditions", type=click.Choice(("lab", "greenhouse")), default="lab", show_default=True,
              help="lab: the papers' still plants in plain view; greenhouse: a swinging truss touched at random, "
                   "a swaying leaf, depth holes, a 10 s time limit (docs/control.md).")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG figures.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output directory.")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole).")
@engine_options
def control(controller, trials, seed, mode, perception, set_name, noise_scale, handeye_error_deg, position_method,
            model, sweeps, sweep_trials, keep_path_occluders, conditions, plots, progress, out, overwrite,
            options) -> None:
    """Monte Carlo evaluation of a controller: success rate (95 % Wilson), time, errors, paper comparison."""
    from ..control.episode_factory import TrialConfig
    from ..control.evaluate import run_control

    if model is not None and mode != "render":
        raise click.UsageError("--model needs --mode render (fast mode has no images)")
    if keep_path_occluders and (set_name or ("grasp" if controller in ("l1va", "l2va", "b2va") else "")) == "grasp":
        raise click.UsageError("--keep-path-occluders applies to the growth-angle set")
    from ..outputs import OutputError, atomic_dir

    try:
        with atomic_dir(out, overwrite) as tmp:  # checked before the work; renamed into place when complete
            try:
                cfg = TrialConfig(controller, mode=mode, perception=perception, noise_scale=noise_scale,
                                  position_method=position_method, model=model, handeye_deg=handeye_error_deg,
                                  scenario_kw={"clear_path": False} if keep_path_occluders else {},
                                  conditions=conditions, threads=options.threads or 1)
                m = run_control(cfg, trials, seed, tmp, set_name=set_name, plots=plots, sweeps=tuple(sweeps),
                                sweep_trials=sweep_trials, options=options, progress=progress).metrics
            except ValueError as e:
                raise click.ClickException(str(e)) from None
    except OutputError as e:
        raise click.UsageError(str(e)) from None
    lo, hi = m["ci95"]
    t = "n/a" if m["mean_time_s"] is None else f"{m['mean_time_s']:.2f} s"
    if m.get("median_time_ci95"):
        t += f", median {m['median_time_s']:.2f} s ({m['median_time_ci95'][0]:.2f}-{m['median_time_ci95'][1]:.2f})"
    click.echo(f"{controller} on {m['set']} ({mode}, {perception}): success {m['successes']}/{m['n']} = "
               f"{100 * m['success_rate']:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %), mean time {t}")
    for v, s in m["by_variant"].items():
        click.echo(f"  {v:>8}: {s['successes']}/{s['n']} = {100 * s['success_rate']:.1f} %  failures {s['failures']}")
    if m["causes"]["counts"]:
        click.echo("  failure causes: " + ", ".join(f"{c} {k}" for c, k in m["causes"]["counts"].items()))
    click.echo(f"wrote {out}/metrics.json, {out}/per_trial.csv")
