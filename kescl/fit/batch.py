"""`kescl fit-batch`: many (capture x model) fits as one job on Dask distributed.

Each fit is one task: the worker reads its capture(s), fits, and writes its
model file atomically (``OUT/<capture stem>.<model>.json``). A job's key is
the SHA-256 of its inputs' bytes, the model name, the fit options and the
kescl version; it is stored in the model file's provenance, and a rerun skips
every job whose output carries the same key. A failing fit becomes a row
of the summary (``OUT/summary.tsv``), never a stop for the others.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import time
import traceback
from pathlib import Path

from kescl import __version__
from kescl.errors import KesclError
from kescl.fileio import atomic_write, check_outputs, sha256_file

SUMMARY = "summary.tsv"
GROUP_SEPARATOR = "+"   # "spec.capture+full.capture" fits both captures together
COLUMNS = ("capture", "model", "status", "loss", "evaluations", "wall_s", "output", "message")
BATCH_FIXED = ("captures", "model_name", "progress", "names", "init")  # set per job, not options


def _job_key(paths: list[str], model: str, options: dict) -> str:
    doc = {"captures": [sha256_file(p) for p in paths], "model": model, "options": options,
           "kescl": __version__}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _stored_key(out: Path) -> str | None:
    try:
        return json.loads(out.read_text())["provenance"]["fit"]["job_key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def fit_options(options: dict) -> dict:
    """The options with fit_model's defaults filled in, so equal fits get equal job keys however asked."""
    from kescl.fit.fitter import fit_model

    params = inspect.signature(fit_model).parameters
    defaults = {k: p.default for k, p in params.items() if k not in BATCH_FIXED and p.default is not p.empty}
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise KesclError(f"fit-batch: unknown fit option(s) {', '.join(unknown)}.")
    merged = {**defaults, **options}
    return json.loads(json.dumps(merged))  # tuples -> lists: the form the key hashes and workers get


def plan_jobs(groups: list[str], models: list[str], out_dir, options: dict) -> list[dict]:
    """One job per (capture group, model); a group is one path or paths joined by '+'."""
    out_dir = Path(out_dir)
    options = fit_options(options)
    jobs, stems = [], {}
    for group in groups:
        paths = [p for p in group.split(GROUP_SEPARATOR) if p]
        stem = "+".join(Path(p).stem for p in paths)
        if stem in stems and stems[stem] != group:
            raise KesclError(f"captures '{stems[stem]}' and '{group}' would both write {stem}.*.json; "
                             f"rename one of them.")
        stems[stem] = group
        for model in models:
            job = {"capture": group, "paths": paths, "model": model, "options": options,
                   "output": str(out_dir / f"{stem}.{model}.json")}
            try:
                job["key"] = _job_key(paths, model, options)
            except OSError as exc:       # a missing file: reported as that fit's failure
                job["key"] = None
                job["error"] = f"cannot read {exc.filename}: {exc.strerror}."
            jobs.append(job)
    return jobs


def run_job(job: dict) -> dict:
    """Run one fit (on a worker) and write its model file; any failure comes back as a row."""
    from kescl.capture import read_capture
    from kescl.fit.fitter import fit_model
    from kescl.models import save_model

    row = {"capture": job["capture"], "model": job["model"], "output": job["output"]}
    t0 = time.perf_counter()
    try:
        if job.get("error"):
            raise KesclError(job["error"])
        caps = [read_capture(p) for p in job["paths"]]
        model, prov = fit_model(caps, job["model"], progress=False, names=job["paths"], **job["options"])
        prov["fit"]["job_key"] = job["key"]
        save_model(job["output"], model, prov)
        row.update(status="fitted", loss=prov["fit"]["loss"]["value"],
                   evaluations=prov["fit"]["evaluations"], wall_s=prov["fit"]["wall_s"], message="")
    except KesclError as exc:
        row.update(status="failed", message=str(exc), wall_s=round(time.perf_counter() - t0, 3))
    except Exception as exc:  # a bug in one fit must not sink the batch; the row keeps the trace's end
        tail = traceback.format_exc().strip().splitlines()[-1]
        row.update(status="failed", message=f"internal error ({type(exc).__name__}): {tail}",
                   wall_s=round(time.perf_counter() - t0, 3))
    return row


def _skipped_row(job: dict) -> dict:
    fit = json.loads(Path(job["output"]).read_text())["provenance"]["fit"]
    return {"capture": job["capture"], "model": job["model"], "output": job["output"], "status": "unchanged",
            "loss": fit["loss"]["value"], "evaluations": fit["evaluations"], "wall_s": fit["wall_s"],
            "message": "inputs and options unchanged since the last run"}


def write_summary(path, rows: list[dict]) -> None:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.6g}"
        return "" if v is None else str(v).replace("\t", " ").replace("\n", " ")
    with atomic_write(path, "w") as fh:
        fh.write("\t".join(COLUMNS) + "\n")
        fh.writelines("\t".join(cell(r.get(c)) for c in COLUMNS) + "\n" for r in rows)


def format_rows(rows: list[dict]) -> str:
    """The summary as an aligned table: each column as wide as its longest cell, numbers right-aligned."""
    cols = [("capture", "<"), ("model", "<"), ("status", "<"), ("loss", ">"), ("evals", ">"), ("wall_s", ">")]
    cells = [[r["capture"], r["model"], r["status"],
              f"{r['loss']:.4g}" if isinstance(r.get("loss"), float) else "",
              str(r.get("evaluations", "") or ""), str(r.get("wall_s", "") or "")] for r in rows]
    widths = [max([len(name)] + [len(c[k]) for c in cells]) for k, (name, _) in enumerate(cols)]
    line = lambda values, tail: (" ".join(f"{v:{a}{w}}" for v, (_, a), w in zip(values, cols, widths))
                                 + f"  {tail}").rstrip()
    return "\n".join([line([n for n, _ in cols], "message")]
                     + [line(c, r.get("message", "")) for c, r in zip(cells, rows)])


def fit_batch(groups: list[str], models: list[str], out_dir, options: dict | None = None,
              scheduler: str | None = None, workers: int | None = None, echo=None,
              force: bool = False) -> list[dict]:
    """Run every (capture group x model) fit on Dask; returns the summary rows (also in OUT/summary.tsv).

    A model file whose fit must be redone replaces the existing one only with
    ``force`` (kescl.fileio.check_outputs); unchanged fits are skipped and
    summary.tsv is the batch's own record, rewritten on every run.
    """
    from dask.distributed import as_completed

    from kescl.cluster import dask_client
    from kescl.fit.fitter import fit_model  # noqa: F401  (import errors surface here, not per task)
    from kescl.models import get_model_class

    options = dict(options or {})
    for m in models:
        get_model_class(m, "fit-batch --models")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise KesclError(f"{out_dir} is a file; fit-batch writes into a folder.")
    jobs = plan_jobs(groups, models, out_dir, options)
    rows: dict[int, dict] = {}
    todo = []
    for i, job in enumerate(jobs):
        if job["key"] is not None and _stored_key(Path(job["output"])) == job["key"]:
            rows[i] = _skipped_row(job)
        else:
            todo.append(i)
    inputs = [p for job in jobs for p in job["paths"]]
    check_outputs([out_dir / SUMMARY], inputs, force=True)       # never over a capture
    check_outputs([jobs[i]["output"] for i in todo], inputs, force=force)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise KesclError(f"cannot make the folder {out_dir} ({exc.strerror}).") from None
    say = echo or (lambda msg: None)
    say(f"{len(jobs)} fit(s): {len(jobs) - len(todo)} unchanged, {len(todo)} to run")
    if todo:
        with dask_client(scheduler, workers) as client:
            futures = {client.submit(run_job, jobs[i], pure=False, key=f"fit-{jobs[i]['key'] or i}-{i}"): i
                       for i in todo}
            done = 0
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    rows[i] = fut.result()
                except Exception as exc:  # the worker itself died
                    rows[i] = {"capture": jobs[i]["capture"], "model": jobs[i]["model"],
                               "output": jobs[i]["output"], "status": "failed",
                               "message": f"the Dask worker failed ({type(exc).__name__}: {exc})"}
                done += 1
                r = rows[i]
                detail = (f"loss {r['loss']:.4g} in {r['wall_s']:.1f} s" if r["status"] == "fitted"
                          else r["message"])
                say(f"[{done}/{len(todo)}] {r['status']} {r['capture']} x {r['model']}: {detail}")
    ordered = [rows[i] for i in range(len(jobs))]
    write_summary(out_dir / SUMMARY, ordered)
    return ordered
