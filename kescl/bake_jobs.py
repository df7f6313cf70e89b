"""One material's bake work (tables and stand-in), here or on Dask (:mod:`kescl.bake`).

Each job is a plain dict, so it travels to a Dask worker as it is; a job never
raises: a failing material comes back as one sentence, and the rest complete.
"""

from __future__ import annotations

import json
import time
import traceback
from pathlib import Path

from kescl.bake_manifest import BAKE_VERSION, MANIFEST
from kescl.errors import KesclError

LOCAL_CLUSTER_MIN = 6          # this many materials to make, or more: an embedded Dask LocalCluster


def bake_material_job(job: dict) -> dict:
    """Make the tables and the stand-in of one material; returns {'manifest'} or {'error'}."""
    try:
        return {"material": job["material"], "manifest": _bake_material(job)}
    except KesclError as exc:
        return {"material": job["material"], "error": str(exc)}
    except Exception as exc:  # one material's bug must not sink the bake; keep the trace's end
        tail = traceback.format_exc().strip().splitlines()[-1]
        return {"material": job["material"], "error": f"internal error ({type(exc).__name__}): {tail}"}


def _bake_material(job: dict) -> dict:
    from kescl.energy import renderable
    from kescl.fileio import atomic_write
    from kescl.models import load_model
    from kescl.standin import fit_surface
    from kescl.usd import write_tables

    options, folder = job["options"], Path(job["folder"])
    model, cap_note = load_model(options["model_file"]), None
    if options.get("grazing_cap") is not None:     # set only for models with the cap (kescl.bake)
        model, cap_note = renderable(model, options["grazing_cap"])
    stem = Path(options["model_file"]).stem
    t0 = time.perf_counter()
    paths = write_tables(model, folder, stem, tuple(options["tables"]),
                         aniso_shape=tuple(options["aniso_shape"]) if options["aniso_shape"] else None,
                         show_progress=job.get("show_progress", False))
    fit = fit_surface(model)
    manifest = {"format": "kescl-bake", "version": BAKE_VERSION, "material": job["material"],
                "hash": job["digest"], "model": model.name, "model_file": options["model_file"],
                "tables": {k: p.name for k, p in paths.items()}, "stand_in": fit.to_dict(),
                "wall_s": round(time.perf_counter() - t0, 3)}
    if cap_note:
        manifest["grazing_cap"] = cap_note
    with atomic_write(folder / MANIFEST, "w") as fh:
        fh.write(json.dumps(manifest, indent=2) + "\n")
    return manifest


def baked_model(options: dict, manifest: dict):
    """The model a material's tables and stand-in were made from: its model file, with the
    grazing cap its manifest records (kescl.energy.with_cap)."""
    from kescl.energy import with_cap
    from kescl.models import load_model

    model = load_model(options["model_file"])
    return with_cap(model, manifest["grazing_cap"]) if manifest.get("grazing_cap") else model


def run_jobs(jobs: list[dict], scheduler: str | None, workers: int | None) -> list[dict]:
    """Each job's result, in order: here for a few, on Dask for many or when a scheduler is named."""
    if not jobs:
        return []
    if scheduler is None and len(jobs) < LOCAL_CLUSTER_MIN:
        return [bake_material_job(j) for j in jobs]
    from kescl.cluster import dask_client

    with dask_client(scheduler, workers) as client:
        quiet = [{**j, "show_progress": False} for j in jobs]
        futures = [client.submit(bake_material_job, j, pure=False, key=f"bake-{j['digest']}-{k}")
                   for k, j in enumerate(quiet)]
        results = []
        for j, fut in zip(jobs, futures):
            try:
                results.append(fut.result())
            except Exception as exc:  # the worker itself died
                results.append({"material": j["material"],
                                "error": f"the Dask worker failed ({type(exc).__name__}: {exc})"})
        return results
