"""``sightline reproduce EXPERIMENT``: re-run a paper's experiment (the registry: :data:`sightline.experiments.EXPERIMENTS`)."""

from __future__ import annotations

import click

from sightline.cli._helpers import SEED, progress


@click.command("reproduce")
@click.argument("experiment")
@click.option("--trials", type=click.IntRange(1, 100000), default=100, show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "json_out", type=click.Path(dir_okay=False, allow_dash=True), default=None,
              help="Also write the result as JSON to this file ('-': print it on stdout instead of the table).")
@click.option("--realistic", is_flag=True, help="fringe only: a real unit's error sources and the error budget.")
@click.option("--quick", is_flag=True, help="with --realistic: 512x384 cameras (about 4x faster).")
@click.option("--lens-seeds", type=click.IntRange(1, 1000), default=None,
              help="liu only: seeds of the real-lens study (default 10; 1: one trial).")
@click.option("--std-seeds", type=click.IntRange(0, 1000), default=None,
              help="liu only: seeds of the sensor's std check (default 6; 0 skips it).")
def reproduce_cmd(experiment, trials, seed, json_out, realistic, quick, lens_seeds, std_seeds):
    """Re-run a paper's experiment and print its table beside the paper's figures.

    EXPERIMENT: echigo, tomasi-zhang, liu, scheimpflug or fringe. --trials is the number of Monte
    Carlo trials for echigo; liu runs at most 3 simulations (it prints how many); tomasi-zhang,
    scheimpflug and fringe run one simulated session and ignore it."""
    from sightline.experiments import get_experiment

    run, mod = get_experiment(experiment)
    if realistic or quick:
        from sightline.errors import SightlineError

        if experiment != "fringe" or not realistic:
            raise SightlineError("--realistic (and --quick with it) apply to 'reproduce fringe' only")
        import functools

        from sightline.experiments import fringe_realistic as mod

        run = functools.partial(mod.reproduce, quick=quick)
    if lens_seeds is not None or std_seeds is not None:
        if experiment != "liu":
            from sightline.errors import SightlineError

            raise SightlineError("--lens-seeds and --std-seeds apply to 'reproduce liu' only")
        import functools

        run = functools.partial(run, **{k: v for k, v in (("lens_seeds", lens_seeds), ("std_seeds", std_seeds))
                                        if v is not None})
    from sightline.experiments import FINISHED_LABELS

    # the total is unknown until the experiment's first call gives it (no guess)
    cb, stop = progress(None, f"reproduce {experiment}", running=experiment not in FINISHED_LABELS)
    try:
        result = run(trials=trials, seed=seed, progress=cb)
    finally:
        stop()
    d = result.to_dict()
    if json_out == "-":                             # the stdout form, like the other verbs' --json
        from sightline.io.atomic import json_text, provenance

        d["provenance"] = provenance()
        click.echo(json_text(d), nl=False)
        return
    if hasattr(mod, "format_table"):
        click.echo(mod.format_table(result))
    choices = d.get("setup", {}).get("choices", {})
    if choices:
        click.echo("choices the paper leaves open:")
        for k, v in choices.items():
            click.echo(f"  {k}: {v}")
    if json_out:
        from sightline.io import atomic_write_json, provenance

        d["provenance"] = provenance()
        atomic_write_json(json_out, d)
        click.echo(f"wrote {json_out}", err=True)


COMMANDS = (reproduce_cmd,)
