"""The seed's headline, measured on every virtual fabric: every model fitted on the 116 specular
samples, on the 200-pose specular-plus plan and on a full capture, each scored on a held-out full
capture of the same fabric.

    python examples/headline.py WORKDIR                      # every virtual fabric (~1 min each, 2 cores)
    python examples/headline.py WORKDIR --fabrics satin,dyed
    python examples/headline.py WORKDIR --loss logrel        # every fit with that loss (default: kescl fit's, log)

It runs the kescl commands it prints (so the table is what a user gets), and
writes WORKDIR/headline.md (the table BENCHMARKS.md quotes) and
WORKDIR/headline.json. Captures already in WORKDIR are reused. Per fabric F,
training and scoring captures come from the virtual OGM with different noise
seeds:

* F/spec.capture     --plan specular, seed 0 (116 samples: the seed's Step 1)
* F/plus.capture     --plan specular-plus, seed 3 (200 samples: Step 1 and 84 D-optimal poses)
* F/train.capture    --plan full --reduced, seed 1 (5,392 samples)
* F/heldout.capture  --plan heldout.plan, seed 2: every fifth pose of the full plan
  (33,424) that is in neither the reduced full plan nor specular-plus: 5,605 poses
  no fit has seen (the whole full plan takes 5.5 minutes per fabric to capture)

Training sets: specular (spec), specular-plus (plus), full (spec + train,
5,508 samples). Scores (formats/losses.md): median and 90th-percentile relative
error and RMS decades over the held-out readings above 1e-3 of their mean.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

MODELS = ["kes", "kes-microfacet", "ggx-aniso", "ward-aniso", "ashikhmin-shirley"]
KES = ("kes", "kes-microfacet")
HERO = "kes-microfacet"
SETS = {"specular": ["spec.capture"], "specular-plus": ["plus.capture"],
        "full": ["spec.capture", "train.capture"]}
PLUS_WITHIN = 1.25       # specular-plus must come within this factor of the full fit's held-out error


def run(cmd: list[str], cwd: Path) -> str:
    print("$ " + " ".join(shlex.quote(str(c)) for c in cmd), flush=True)
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"headline: `{' '.join(map(str, cmd))}` failed: {done.stderr.strip()}")
    return done.stdout


HELDOUT_STRIDE = 5


def write_heldout_plan(path: Path) -> None:
    """Poses of the full plan that no training plan measures, every HELDOUT_STRIDE-th."""
    import numpy as np

    from kescl.capture.plans import canonical_poses, full_plan, load_plan

    full = canonical_poses(full_plan())
    seen = np.vstack([canonical_poses(full_plan(reduced=True)), load_plan("specular-plus").poses])
    seen_keys = {tuple(p) for p in np.round(seen, 6).tolist()}
    unseen = np.array([p for p in np.round(full, 6).tolist() if tuple(p) not in seen_keys])
    poses = unseen[::HELDOUT_STRIDE]
    path.write_text("# held-out poses: full plan minus full-reduced and specular-plus, every "
                    f"{HELDOUT_STRIDE}th\n" + "".join("%g %g %g %g\n" % tuple(p) for p in poses.tolist()))


def fabric_rows(kescl: str, fabric: str, work: Path, loss: str) -> list[dict]:
    work.mkdir(parents=True, exist_ok=True)
    sim = ["--port", "sim", "--sim-fabric", fabric]
    if not (work / "heldout.plan").exists():
        write_heldout_plan(work / "heldout.plan")
    captures = {"spec.capture": ["--plan", "specular", "--sim-seed", "0"],
                "plus.capture": ["--plan", "specular-plus", "--sim-seed", "3"],
                "train.capture": ["--plan", "full", "--reduced", "--sim-seed", "1"],
                "heldout.capture": ["--plan", "heldout.plan", "--sim-seed", "2"]}
    for name, plan in captures.items():
        if not (work / name).exists():
            run([kescl, "capture", *sim, *plan, "-o", name], work)
    rows = []
    for model in MODELS:
        for label, inputs in SETS.items():
            out = f"{model}.{label}.json"
            if (work / out).exists():
                (work / out).unlink()          # always a fresh fit: the times are this run's
            run([kescl, "fit", *inputs, "--model", model, "--loss", loss, "-o", out], work)
            score = json.loads(run([kescl, "score", out, "heldout.capture", "--json"], work))
            fit = json.loads((work / out).read_text())["provenance"]["fit"]
            rows.append({"fabric": fabric, "model": model, "training": label, "samples": fit["samples"],
                         "mode": fit["mode"], "loss": fit["loss"]["name"],
                         "fit_s": fit["wall_s"], "evaluations": fit["evaluations"],
                         "held": sorted(fit["held"]), "heldout_samples": score["samples"],
                         **{k: score[k] for k in ("median_rel_err", "p90_rel_err", "rms_decades", "floor",
                                                  "log_rmse", "rel_err")}})
    return rows


def verdicts(rows: list[dict]) -> list[str]:
    """The issue's three claims, per fabric, on held-out RMS decades (median relative error beside)."""
    at = {(r["model"], r["training"]): r for r in rows}
    lines = []
    for label in ("specular", "specular-plus"):
        hero = at[(HERO, label)]
        peer = min((at[(m, label)] for m in MODELS if m not in KES), key=lambda r: r["rms_decades"])
        ok = hero["rms_decades"] < peer["rms_decades"]
        lines.append(f"{HERO} from {label} ({hero['samples']}): {hero['rms_decades']:.3f} decades, median "
                     f"{hero['median_rel_err']:.3f}; best analytic model on the same samples {peer['model']} "
                     f"{peer['rms_decades']:.3f}, median {peer['median_rel_err']:.3f}: "
                     f"{'beats it' if ok else 'does NOT beat it'}.")
    plus, full = at[(HERO, "specular-plus")], at[(HERO, "full")]
    ratio = plus["rms_decades"] / full["rms_decades"]
    lines.append(f"{HERO} specular-plus / full: {ratio:.2f}x the full fit's held-out RMS decades "
                 f"({'within' if ratio <= PLUS_WITHIN else 'NOT within'} {PLUS_WITHIN}x).")
    return lines


def table(rows: list[dict]) -> list[str]:
    lines = ["| model | training (samples) | mode | fit time (s) | held-out median rel. error | "
             "held-out p90 rel. error | held-out RMS decades |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['training']} ({r['samples']}) | {r['mode']} | {r['fit_s']:.1f} | "
                     f"{r['median_rel_err']:.3f} | {r['p90_rel_err']:.3f} | {r['rms_decades']:.3f} |")
    return lines


def main() -> None:
    from kescl.capture.fabric import FABRICS
    from kescl.fit.losses import DEFAULT_LOSS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("workdir", type=Path)
    ap.add_argument("--fabrics", default=",".join(FABRICS), help="Comma-separated virtual fabrics (default: all).")
    ap.add_argument("--loss", default=DEFAULT_LOSS,
                    help=f"The fitting loss of every fit (formats/losses.md; default {DEFAULT_LOSS}, kescl fit's).")
    args = ap.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    kescl = shutil.which("kescl", path=str(Path(sys.executable).parent)) or "kescl"
    fabrics = [f.strip() for f in args.fabrics.split(",") if f.strip()]
    unknown = sorted(set(fabrics) - set(FABRICS))
    if unknown:
        sys.exit(f"headline: unknown fabric(s) {', '.join(unknown)}; choose from {', '.join(FABRICS)}.")
    all_rows, text = [], []
    for fabric in fabrics:
        rows = fabric_rows(kescl, fabric, work / fabric, args.loss)
        all_rows += rows
        text += [f"### {fabric}", "", f"Scored on {fabric}/heldout.capture ({rows[0]['heldout_samples']} samples; "
                 f"relative errors over readings above {rows[0]['floor']:.2g} 1/sr); every fit with the "
                 f"{args.loss} loss.", "", *table(rows), "",
                 *[f"- {v}" for v in verdicts(rows)], ""]
        (work / "headline.md").write_text("\n".join(text))
        (work / "headline.json").write_text(json.dumps(all_rows, indent=2) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
