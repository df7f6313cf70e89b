"""Fitting commands: fit, score, fit-batch (library: kescl.fit)."""

from __future__ import annotations

import json
import sys

import click

from kescl.cli.base import force_option, main
from kescl.errors import KesclError

# kescl.fit.losses.LOSSES and DEFAULT_LOSS, spelled out so that `kescl --help` needs no fitting stack
# (tests/test_fit_cli.py checks they agree)
LOSS_CHOICES = ("log", "logrel", "l2", "rel", "cauchy", "huber")
DEFAULT_LOSS = "log"


def _parse_fix(items, choice_names=frozenset()) -> dict:
    """NAME=VALUE pairs; VALUE a number or comma-separated numbers (RGB, a curve), or for a choice
    parameter (``choice_names``, e.g. masking) the name of one of its choices (the model checks it)."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise KesclError(f"--fix '{item}' is not NAME=VALUE (e.g. --fix eta=1.5 or --fix diffuse=0.3,0.04,0.05).")
        if name in choice_names:
            out[name] = text.strip()
            continue
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise KesclError(f"--fix {name}: '{text}' is not a number or a comma-separated list of numbers.") from None
        out[name] = values[0] if len(values) == 1 else values
    return out


def fit_options(f):
    """The options fit and fit-batch share (one definition, one meaning)."""
    options = [
        click.option("--mode", type=click.Choice(["auto", "seed", "free"]), default="auto", show_default=True,
                     help="seed: KES curves from the specular-plane samples, the rest fitted; free: bounded "
                          "fit of every free parameter; auto: seed for kes/kes-microfacet, else free."),
        click.option("--optimizer", default=None,
                     help="GLOBAL+LOCAL or LOCAL, e.g. GN_CRS2_LM+LN_BOBYQA (default), G_MLSL_LDS+LN_SBPLX, "
                          "GN_DIRECT_L+LD_LBFGS, LN_BOBYQA."),
        click.option("--loss", type=click.Choice(LOSS_CHOICES), default=DEFAULT_LOSS, show_default=True,
                     help="log: cosine-weighted log, logrel: the same with its offset at 1e-3 of the mean "
                          "reading (the diffuse floor counts relatively, as in the scores), l2: plain L2, rel: relative L2, cauchy/huber: the log "
                          "residual under a robust loss, for captures with outliers (formats/losses.md)."),
        click.option("--seed", "rng_seed", type=int, default=0, show_default=True,
                     help="Random seed of the global stage and extra starts."),
        click.option("--starts", type=click.IntRange(1, 64), default=None,
                     help="Local polishes from distinct points (default 3)."),
        click.option("--smooth", type=click.IntRange(0, 20), default=0, show_default=True,
                     help="Seed curves: passes of a [1 2 1]/4 filter on log rho along theta_h (noise)."),
        click.option("--rgb", type=click.Choice(["auto", "per-channel", "achromatic"]), default="auto",
                     show_default=True, help="RGB parameters per channel, or one grey value each."),
        click.option("--fix", "fix_items", multiple=True, metavar="NAME=VALUE",
                     help="Hold a parameter at a value (repeatable), e.g. eta=1.5, diffuse=0.3,0.04,0.05 "
                          "or masking=v-cavity."),
        click.option("--free", "free_names", multiple=True, metavar="NAME",
                     help="Also fit a parameter the schema holds fixed (repeatable), e.g. pole_cap."),
        click.option("--free-curves", is_flag=True, help="Free mode, KES models: fit the four curves too."),
        click.option("--max-time", type=click.FloatRange(min=0.1), default=None,
                     help="Wall-clock budget in seconds; the best point so far is kept."),
    ]
    for opt in reversed(options):
        f = opt(f)
    return f


def _choice_names() -> frozenset:
    """The choice parameters of every model (--fix takes a choice's name for them)."""
    from kescl.models import MODELS
    return frozenset(c.name for cls in MODELS.values() for c in cls.choices)


def _fit_kwargs(mode, optimizer, loss, rng_seed, starts, smooth, rgb, fix_items, free_names, free_curves,
                max_time) -> dict:
    return {"mode": mode, "optimizer": optimizer, "loss": loss, "seed": rng_seed, "starts": starts,
            "smooth": smooth, "rgb": rgb, "fix": _parse_fix(fix_items, _choice_names()) or None,
            "free": list(free_names),
            "free_curves": free_curves, "max_time": max_time}


@main.command()
@click.argument("captures", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--model", "model_name", required=True, help="Model to fit (`kescl models` lists them), e.g. kes.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Model file to write.")
@click.option("--init", "init_file", type=click.Path(dir_okay=False), default=None,
              help="Start from this model file's parameters (free mode: also the KES curves).")
@fit_options
@force_option
def fit(captures, model_name, output, init_file, force, **options):
    """Fit a model to one or more captures and write it with its provenance.

    \b
    Examples:
      kescl fit spec.capture --model kes -o kes.json            # the seed: 116 samples
      kescl fit spec.capture full.capture --model kes -o kes.json
      kescl fit full.capture --model ggx-aniso -o ggx.json
    """
    from kescl.capture import read_capture
    from kescl.fileio import check_outputs
    from kescl.fit import fit_model
    from kescl.models import load_model, save_model

    check_outputs([output], [*captures, init_file], force=force)
    caps = [read_capture(p) for p in captures]
    init = load_model(init_file) if init_file else None
    model, prov = fit_model(caps, model_name, names=list(captures), init=init, **_fit_kwargs(**options))
    save_model(output, model, prov)
    f = prov["fit"]
    click.echo(f"kescl fit: wrote {output}: {model_name} ({f['mode']} mode) on {f['samples']} samples, "
               f"{f['loss']['name']} loss {f['loss']['value']:.4g}, {f['evaluations']} evaluations in "
               f"{f['wall_s']:.1f} s ({f['optimizer']['name']})", err=True)
    seed = f.get("seed_curves") or {}
    if seed.get("floored_nodes"):
        where = "; ".join(f"{name} at theta_h {', '.join(f'{t:g}' for t in ts)} deg"
                          for name, ts in seed["floored_nodes"].items())
        click.echo(f"kescl fit: {seed['dark_readings']} dark or zero reading(s) on the specular plane; "
                   f"curve node(s) raised to the model's lower bound: {where}.", err=True)
    reasons: dict[str, list[str]] = {}
    for name, why in f["held"].items():
        if name in f.get("raised", {}):
            click.echo(f"kescl fit: {name} {why}", err=True)   # not at its starting value
            continue
        reasons.setdefault(why, []).append(name)
    for why, held in reasons.items():
        click.echo(f"kescl fit: held {', '.join(held)} at the starting value: {why}", err=True)


@main.command()
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.argument("captures", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--floor", type=click.FloatRange(min=0.0, min_open=True), default=None, metavar="1/SR",
              help="Measured values at or below this are left out of the median/p90 relative error and "
                   "RMS decades (default: 1e-3 x the mean measured value).")
def score(model_file, captures, as_json, floor):
    """Report a model's error: median and 90th-percentile relative error, RMS decades, RMSE, log-RMSE.

    Definitions: formats/losses.md ("Scores"). With several captures the
    samples are pooled.
    """
    from kescl.capture import read_capture
    from kescl.fit import score_model
    from kescl.fit.score import format_score
    from kescl.models import load_model

    model = load_model(model_file)
    result = score_model(model, [read_capture(p) for p in captures], floor)
    result = {"model_file": model_file, "captures": list(captures), **result}
    if as_json:
        click.echo(json.dumps(result))
    else:
        click.echo(format_score(result, f"{model_file} ({model.name}) against {', '.join(captures)}"))


@main.command("fit-batch")
@click.argument("captures", nargs=-1, required=True)
@click.option("--models", required=True, help="Comma-separated models to fit to every capture.")
@click.option("-o", "--out-dir", required=True, type=click.Path(file_okay=False),
              help="Folder for the model files and summary.tsv.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler to use (e.g. tcp://host:8786); default: an embedded LocalCluster.")
@click.option("--workers", type=click.IntRange(1, 256), default=None,
              help="LocalCluster worker processes (default: Dask's choice for this machine).")
@fit_options
@force_option
def fit_batch_cmd(captures, models, out_dir, scheduler, workers, force, **options):
    """Fit every (capture x model) pair as one Dask job; reruns skip unchanged fits.

    A CAPTURE may join several files with '+' (spec.capture+full.capture)
    to fit them together. Each fit writes OUT/<capture stem>.<model>.json;
    OUT/summary.tsv lists every fit with its status, and a failing fit is
    reported there without stopping the others.
    """
    from kescl.fit.batch import fit_batch, format_rows

    names = [m.strip() for m in models.split(",") if m.strip()]
    if not names:
        raise KesclError("--models names no model.")
    echo = lambda msg: click.echo(f"kescl fit-batch: {msg}", err=True)  # noqa: E731
    rows = fit_batch(list(captures), names, out_dir, _fit_kwargs(**options), scheduler=scheduler,
                     workers=workers, echo=echo, force=force)
    click.echo(format_rows(rows))
    failed = sum(r["status"] == "failed" for r in rows)
    if failed:
        click.echo(f"kescl fit-batch: {failed} of {len(rows)} fit(s) failed; see {out_dir}/summary.tsv.", err=True)
        sys.exit(1)
