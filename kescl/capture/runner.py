"""Run a plan on an OGM (:mod:`kescl.capture.ogm`): calibrate on the white plate, measure, journal.

Every sample is appended to the journal and fsynced before the next move, so
``resume`` after any kind of stop (SIGKILL included) measures exactly the
poses that are not yet in it. When the journal holds the whole plan it is
turned into the capture file (atomically) and removed.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from kescl import __version__
from kescl.capture import protocol as P
from kescl.capture.file import Capture, utc_now, write_capture
from kescl.capture.journal import Journal, JournalWriteError, capture_lock, journal_path
from kescl.capture.link import LinkError
from kescl.capture.ogm import Ogm, connect
from kescl.capture.plans import Plan, canonical_poses, load_plan, order_poses
from kescl.errors import KesclError
from kescl.fileio import check_outputs
from kescl.progress import progress

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_RETRIES = 5


def fmt_duration(seconds: float) -> str:
    """'2 h 05 min', '3 min 20 s', '12.3 s'."""
    if seconds >= 3600:
        return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"
    if seconds >= 60:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{seconds:.1f} s"


def _plan_from_header(header: dict, jpath) -> Plan:
    plan = Plan(header["plan"]["name"], canonical_poses(header["plan"]["poses"]))
    if plan.sha256 != header["plan"]["sha256"]:
        raise KesclError(f"journal {jpath} line 1: the plan does not match its recorded hash, so the "
                         f"journal is damaged and cannot be resumed safely.")
    return plan


def run_capture(out_path, plan: str | None = None, port: str | None = None, *, resume: bool = False,
                reduced: bool = False, sim=None, timeout: float = DEFAULT_TIMEOUT_S,
                retries: int = DEFAULT_RETRIES, force: bool = False,
                echo: Callable[[str], None] | None = None) -> Capture:
    """Capture ``plan`` from the OGM on ``port`` into ``out_path``, or resume its journal.

    ``sim`` (a SimOptions) configures the virtual OGM when ``port`` is "sim".
    Status lines (sample count, estimated time) go to ``echo``.
    """
    echo = echo or (lambda _msg: None)
    out = Path(out_path)
    if resume and not out.parent.is_dir():       # before locking, which would make the folder
        raise KesclError(f"{out} has no journal to resume; start it with `kescl capture --plan ... -o {out}`.")
    with capture_lock(out):             # a second capture or resume of this name is refused at once
        return _run_locked(out, plan, port, resume=resume, reduced=reduced, sim=sim, timeout=timeout,
                           retries=retries, force=force, echo=echo)


def _run_locked(out: Path, plan, port, *, resume, reduced, sim, timeout, retries, force, echo) -> Capture:
    jpath = journal_path(out)
    session = 0
    if resume:
        if not jpath.exists():
            raise KesclError(f"{out} has no journal to resume" +
                             (" (the capture is complete)." if out.exists() else
                              f"; start it with `kescl capture --plan ... -o {out}`."))
        journal = Journal.open(jpath)
        header = journal.header
        the_plan = _plan_from_header(header, jpath)
        # Each resume gets a new device session (fresh virtual noise and faults), even after a
        # resume that failed before measuring: its session record is written before connecting.
        session = 1 + sum(r["kind"] == "session" for r in journal.records)
        port = port or header["port"]
        if port == "sim" and header.get("sim"):
            from kescl.capture.device import SimOptions
            try:
                sim = SimOptions(**header["sim"])
            except KesclError as exc:
                journal.close()
                raise KesclError(f"journal {jpath} line 1: {exc}") from None
    else:
        if jpath.exists():
            raise KesclError(f"an unfinished capture journal {jpath} exists; continue it with "
                             f"`kescl capture --resume {out}` or delete it to start over.")
        if port is None or plan is None:
            raise KesclError("a new capture needs --port and --plan.")
        plan_file = None if plan in ("specular", "full") else plan
        check_outputs([out], [plan_file], force=force)
        the_plan = load_plan(plan, reduced)
        journal = None
    done = _done_indices(journal, the_plan) if journal else set()
    if journal is not None and len(done) == the_plan.n:
        return _finish(out, journal, the_plan, link_stats=None)
    already = f", {len(done)} already in the journal" if done else ""
    echo(f"plan {the_plan.name}: {the_plan.n} samples{already}")
    if journal is not None:
        try:
            _start_session(journal, the_plan.n - len(done))
        except JournalWriteError as exc:
            journal.close()
            raise KesclError(f"{str(exc).rstrip('.')}, so `kescl capture --resume {out}` continues "
                             f"once the problem is fixed (e.g. space freed).") from None
    new = journal is None
    try:
        with connect(port, sim, timeout, retries, session) as link:
            ogm = Ogm(link)
            axes = _plan_axes(the_plan, ogm)
            if journal is None:
                journal = Journal.create(jpath, {
                    "plan": {"name": the_plan.name, "sha256": the_plan.sha256,
                             "poses": the_plan.poses.tolist()},
                    "port": port, "sim": sim.to_dict() if port == "sim" else ogm.sim,
                    "device": ogm.identity, "started": utc_now(),
                    "white_reference": {"plate": ogm.white_plate, "reflectance": ogm.white_reflectance},
                    "driver": {"kescl": __version__, "timeout_s": timeout, "retries": retries},
                })
            elif {k: journal.header["device"][k] for k in ("maker", "model", "serial")} != \
                    {k: ogm.identity[k] for k in ("maker", "model", "serial")}:
                raise KesclError(f"the OGM on {link.port} is {ogm.identity['model']} serial "
                                 f"{ogm.identity['serial']}, but the journal was started on serial "
                                 f"{journal.header['device']['serial']}; resume on the same device.")
            if new:
                _start_session(journal, the_plan.n)
            _measure(ogm, the_plan, axes, journal, done, echo)
            stats = dict(link.stats)
    except LinkError as exc:
        if journal is None:
            raise
        journal.close()
        raise KesclError(f"{str(exc).rstrip('.')}; the journal {jpath} is intact, so "
                         f"`kescl capture --resume {out}` continues once the device answers.") from None
    except JournalWriteError as exc:
        journal.close()
        raise KesclError(f"{str(exc).rstrip('.')}, so `kescl capture --resume {out}` continues "
                         f"once the problem is fixed (e.g. space freed).") from None
    except BaseException:
        if journal is not None:
            journal.close()
        raise
    return _finish(out, journal, the_plan, link_stats=stats)


def _done_indices(journal: Journal, plan: Plan) -> set[int]:
    done = set()
    for rec in journal.records:
        if rec.get("kind") == "sample":
            i = rec["i"]
            if i in done or not 0 <= i < plan.n:
                raise KesclError(f"journal {journal.path} holds sample {i} twice or out of the plan; "
                                 f"it is damaged.")
            done.add(i)
    return done


def _plan_axes(plan: Plan, ogm: Ogm) -> np.ndarray:
    """Axis positions for every pose, checked against the device's limits."""
    axes = np.column_stack(P.fabric_to_axes(*plan.poses.T))
    out = (axes < ogm.limits[:, 0]) | (axes > ogm.limits[:, 1])
    if out.any():
        k, j = np.argwhere(out)[0]
        raise KesclError(f"plan {plan.name} pose {k + 1} {plan.poses[k].tolist()} needs axis "
                         f"{P.AXES[j]} = {axes[k, j]:g} degrees, outside the OGM's "
                         f"{ogm.limits[j, 0]:g}..{ogm.limits[j, 1]:g}.")
    return axes


def _start_session(journal: Journal, remaining: int) -> None:
    journal.append({"kind": "session", "started": utc_now(), "time": time.time(), "remaining": remaining})


def _measure(ogm: Ogm, plan: Plan, axes: np.ndarray, journal: Journal, done: set[int], echo) -> None:
    remaining = np.array([i for i in range(plan.n) if i not in done], dtype=np.int64)
    ogm.ensure_homed()
    whites, step_s = _calibrate_white(ogm, sorted(set(plan.poses[remaining, 0].tolist())), journal)
    order, travel_s = order_poses(axes[remaining], ogm.speeds, ogm.settle_s, start=ogm.position)
    remaining = remaining[order]
    echo(f"estimated time for {remaining.size} samples: {fmt_duration(travel_s + step_s * remaining.size)} "
         f"(axis travel {fmt_duration(travel_s)}; fabric exposures may add to it)")
    rate_hint = 0.1 * max(w.max() for w in whites.values()) if whites else 1.0
    with progress(total=plan.n, desc="capture", unit="sample", initial=len(done)) as bar:
        for i in remaining.tolist():
            pos = ogm.move(axes[i])
            reading = ogm.bracketed_read(rate_hint)
            rate_hint = max(reading.rate.max(), 1e-6)
            white = whites[plan.poses[i, 0]]
            f = reading.rate / white * (ogm.white_reflectance / math.pi)
            journal.append({
                "kind": "sample", "i": i, "pos": pos.tolist(),
                "geometry": [float(a) for a in P.axes_to_fabric(*pos)],
                "f": f.tolist(), "raw": reading.mean.tolist(), "spread": reading.spread.tolist(),
                "exposure_ms": reading.exposure_ms, "white": white.tolist(), "time": time.time(),
            })
            bar.update(1)


def _calibrate_white(ogm: Ogm, thetas: list[float], journal: Journal) -> tuple[dict, float]:
    """White-plate signal rate (DN/ms) at every incidence the remaining poses use, and the
    median seconds a step took beyond its axis travel (a sample costs the same exchanges).

    The plate is a Lambertian standard, so its radiance depends on the light's
    zenith only: one reading per distinct theta_i calibrates every view.
    """
    if not thetas:
        return {}, 0.0
    whites, overheads = {}, []
    ogm.white(True)
    rate_hint = 1.0
    for theta in thetas:
        started = time.monotonic()
        target = ogm.position.copy()
        target[0] = theta
        travel = float(P.travel_time(ogm.position, target, ogm.speeds, ogm.settle_s))
        ogm.move(target)
        r = ogm.bracketed_read(rate_hint)
        rate_hint = r.rate.max()
        whites[theta] = r.rate
        journal.append({"kind": "white", "theta_i": theta, "rate": r.rate.tolist(),
                        "raw": r.mean.tolist(), "spread": r.spread.tolist(),
                        "exposure_ms": r.exposure_ms, "roi_pixels": ogm.roi_pixels, "time": time.time()})
        overheads.append(time.monotonic() - started - travel)
    ogm.white(False)
    return whites, max(float(np.median(overheads)), 0.0)


def _finish(out: Path, journal: Journal, plan: Plan, link_stats) -> Capture:
    """Turn a complete journal into the capture file (rows in plan order) and remove the journal."""
    samples = sorted((r for r in journal.records if r.get("kind") == "sample"), key=lambda r: r["i"])
    if [r["i"] for r in samples] != list(range(plan.n)):
        raise KesclError(f"journal {journal.path} does not hold every pose of plan {plan.name} once.")
    whites = [r for r in journal.records if r.get("kind") == "white"]
    sessions = [r for r in journal.records if r.get("kind") == "session"]
    header = journal.header
    # Active time: from each session's start to its last record (gaps between kills excluded).
    duration, bounds = 0.0, [r["time"] for r in sessions] + [math.inf]
    for start, stop in zip(bounds[:-1], bounds[1:]):
        times = [r["time"] for r in journal.records if start <= r.get("time", -1) < stop]
        duration += max(times) - start
    g = np.array([r["geometry"] for r in samples])
    meta = {
        "device": header["device"], "port": header["port"], "sim": header.get("sim"),
        "plan": {"name": plan.name, "sha256": plan.sha256, "n_poses": plan.n},
        "white_reference": {
            **header["white_reference"],
            "readings": [{k: w[k] for k in ("theta_i", "rate", "raw", "spread", "exposure_ms", "time")}
                         for w in whites],
        },
        "roi_pixels": next((w["roi_pixels"] for w in reversed(whites)), None),
        "started": header["started"], "finished": utc_now(), "duration_s": round(duration, 3),
        "sessions": len(sessions), "channels": 3, "driver": header.get("driver"), "link": link_stats,
    }
    cap = Capture(meta=meta, theta_i=g[:, 0], phi_i=g[:, 1], theta_o=g[:, 2], phi_o=g[:, 3],
                  value=np.array([r["f"] for r in samples]), raw=np.array([r["raw"] for r in samples]),
                  spread=np.array([r["spread"] for r in samples]),
                  exposure=np.array([r["exposure_ms"] for r in samples]),
                  white=np.array([r["white"] for r in samples]))
    try:
        write_capture(out, cap)
    except KesclError as exc:
        journal.close()
        raise KesclError(f"{str(exc).rstrip('.')}; the journal {journal.path} holds every sample, so "
                         f"`kescl capture --resume {out}` writes the capture once that is fixed.") from None
    journal.remove()
    return cap


def capture_sim(plan="specular", out_path="sim.capture", seed: int = 0, noise: float = 1.0,
                speedup: float | None = None, fault_rate: float = 0.0, reduced: bool = False,
                fabric: str = "satin", timeout: float = 0.5, retries: int = DEFAULT_RETRIES,
                echo=None) -> Capture:
    """Capture ``plan`` from a fresh virtual OGM on a real pty (in this process), in one call."""
    from kescl.capture.device import MAX_SPEEDUP, SimOptions
    sim = SimOptions(fabric=fabric, seed=seed, noise=noise, fault_rate=fault_rate,
                     speedup=MAX_SPEEDUP if speedup is None else speedup)
    return run_capture(out_path, plan, "sim", reduced=reduced, sim=sim, timeout=timeout,
                       retries=retries, force=True, echo=echo)
