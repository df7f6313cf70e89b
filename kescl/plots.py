"""The seed paper's figures for one fabric, from its captures and (optionally) its fitted model
(`kescl plot`).

Each figure is made when the captures hold the samples it needs, and says
which seed figure it stands for:

* ``specular.png`` (Fig. 12): the specular-plane BRDF against the deviation
  from the mirror direction, theta_o - theta_i, for the four orientations;
  light and camera 90 degrees apart in the plane of incidence.
* ``orientation.png`` (Figs. 17 and 24): around the orientation circle (the
  plane of incidence's azimuth) at deviations -60, 0 and +60 degrees: the
  measured specular-plane samples against the model, without the four-leaf
  correction (its a set to 0) and with it. Without a model, the KES
  interpolation of the capture's own four curves (kescl.fit.seed).
* ``hemisphere-weft.png``, ``-bias``, ``-warp`` (Figs. 13-15 measured,
  20-21 modelled): light from the weft (phi_i = 0), the bias (45) and the
  warp (90); every sample drawn at rho * wo, the reflectance "solid", seen
  on the weft-warp, weft-normal and warp-normal planes, coloured by incidence.
* ``plane.png`` (Figs. 22-23): the BRDF in the plane of incidence at
  incidence 30 and 45 degrees from the weft, bias and warp, measured and modelled.
* ``error-map.png``: log10(model / measured) over the outgoing hemisphere for
  each incidence direction (needs a model).

Values are the mean of the R, G and B BRDF (1/sr). Sample geometry comes
from kescl.geometry.sample_angles (the same test fitting uses); models are
evaluated by their float64 OpenCL kernel, as scoring does. Figures are drawn
on matplotlib Figure objects (the Agg canvas), never through pyplot, so a
caller's backend is left alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write

DPI = 100
DEVIATIONS_DEG = (-60.0, 0.0, 60.0)       # the seed's Fig. 17 panels
INCIDENCE_GROUPS = (("weft", 0.0), ("bias", 45.0), ("warp", 90.0))
PLANE_INCIDENCES_DEG = (30.0, 45.0)       # the seed's Figs. 22-23
AZIMUTH_TOL_DEG = 1.0                     # |phi - target| for a sample to count as in a group or plane
DEVIATION_TOL_DEG = 1.5                   # |deviation - target| on the orientation circle
MIN_GROUP_SAMPLES = 20
ERROR_CLIP = 1.0                          # the error map's colour range, log10 units
ERROR_FLOOR = 1e-4                        # 1/sr: smaller values count as this in log errors
# Every file make_plots may write (the overwrite check runs before any figure is drawn).
FIGURES = ("specular.png", "orientation.png", *(f"hemisphere-{name}.png" for name, _ in INCIDENCE_GROUPS),
           "plane.png", "error-map.png")
SOLID_FLOOR = 1e-3                        # 1/sr: the reflectance solid's radius is log10(rho / this)
ORIENTATION_COLOURS = {0: "#1f77b4", 45: "#2ca02c", 90: "#d62728", 135: "#9467bd"}
ORIENTATION_NAMES = {0: "0° (weft)", 45: "45° (bias)", 90: "90° (warp)", 135: "135° (bias)"}
VALUE_LABEL = "BRDF, mean of R, G, B (1/sr)"


@dataclass
class _Data:
    """The pooled samples with the angles every figure selects by (degrees)."""

    wi: np.ndarray
    wo: np.ndarray
    rho: np.ndarray           # channel-mean BRDF, 1/sr
    theta_i: np.ndarray
    phi_i: np.ndarray
    theta_o: np.ndarray
    phi_o: np.ndarray
    specular: np.ndarray      # in the specular plane (theta_d = 45, light and camera opposite)
    label: np.ndarray         # nearest of 0, 45, 90, 135 to the half vector's azimuth mod 180
    captures: list            # the captures pooled (the KES curves are read from them)

    @property
    def deviation(self) -> np.ndarray:
        """Camera offset from the mirror direction, theta_o - theta_i (specular-plane samples)."""
        return self.theta_o - self.theta_i


def _gather(captures) -> _Data:
    from kescl.fit.samples import pool
    from kescl.geometry import nearest_orientation, sample_angles
    from kescl.geometry import vec_to_sph

    caps = captures if isinstance(captures, (list, tuple)) else [captures]
    names = [c.meta.get("path") or f"capture {k + 1}" for k, c in enumerate(caps)]
    s = pool(caps, names)
    ti, pi_ = vec_to_sph(s.wi)
    to, po = vec_to_sph(s.wo)
    ang = sample_angles(s.wi, s.wo)
    return _Data(s.wi, s.wo, s.value.mean(axis=1), np.degrees(ti), np.degrees(pi_) % 360.0,
                 np.degrees(to), np.degrees(po) % 360.0, ang["specular_plane"],
                 nearest_orientation(ang["psi"]), list(caps))


def _model_rho(model, wi, wo) -> np.ndarray:
    """Channel-mean BRDF (1/sr) of a model at direction pairs, from its float64 kernel."""
    from kescl.cl.evaluate import evaluate

    if len(wi) == 0:
        return np.zeros(0)
    return evaluate(model, wi, wo, "float64").mean(axis=1)


def _specular_pose(psi_deg, deviation_deg):
    """(wi, wo) of the specular-plane pose: plane of incidence at psi, camera deviation from the mirror."""
    from kescl.geometry import angles_to_dirs

    psi, dev = np.broadcast_arrays(np.radians(psi_deg), np.radians(deviation_deg))
    return angles_to_dirs(0.25 * np.pi - 0.5 * dev, psi, 0.25 * np.pi + 0.5 * dev, psi + np.pi)


def _angle_dist(a, b) -> np.ndarray:
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def _save(fig, path: Path) -> Path:
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=DPI)
    return path


# --- Fig. 12 -----------------------------------------------------------------------------

def plot_specular(data: _Data, model, path: Path) -> Path | str:
    """Specular-plane BRDF against deviation for the four orientations (seed Fig. 12)."""
    if not data.specular.any():
        return "no specular-plane samples (capture with --plan specular)"
    fig = _figure(9.0, 3.8)
    axes = fig.subplots(1, 2)
    dev_line = np.linspace(-88.0, 88.0, 353)
    for psi in ORIENTATION_COLOURS:
        at = data.specular & (data.label == psi)
        if not at.any():
            continue
        x, y = data.deviation[at], data.rho[at]
        order = np.argsort(x)
        colour = ORIENTATION_COLOURS[psi]
        for ax in axes:
            ax.plot(x[order], y[order], "o", ms=3.5, color=colour, mfc="none",
                    label=f"{ORIENTATION_NAMES[psi]} measured")
            if model is None:
                ax.plot(x[order], y[order], "-", lw=0.8, color=colour, alpha=0.6)
        if model is not None:
            line = _model_rho(model, *_specular_pose(psi, dev_line))
            for ax in axes:
                ax.plot(dev_line, line, "-", lw=1.2, color=colour, label=f"{ORIENTATION_NAMES[psi]} model")
    axes[1].set_yscale("log")
    for ax, title in zip(axes, ("(a) linear", "(b) logarithmic")):
        ax.set_xlabel("deviation from the mirror direction, θo − θi (degrees)")
        ax.set_ylabel(VALUE_LABEL)
        ax.set_title(title, fontsize=10)
        ax.set_xlim(-90, 90)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2 if model is not None else 1)
    fig.suptitle("Specular-plane reflectance, light and camera 90° apart (seed Fig. 12)", fontsize=11)
    return _save(fig, path)


# --- Figs. 17 and 24 ---------------------------------------------------------------------

def _kes_before_after(model, data: _Data):
    """[(row title, model)]: the model without and with its four-leaf correction, or the capture's
    own KES interpolation when no model is given."""
    if model is None:
        from kescl.fit.seed import specular_curves
        from kescl.models import MODELS

        try:
            curves = specular_curves(data.captures)
        except KesclError:
            return []
        kes = MODELS["kes"]({**curves, "diffuse": 0.0, "specular": 1.0}, source="the capture's curves")
        return [("KES interpolation of the four measured curves", kes)]
    if "correction_a" not in model.params:
        return [(f"model ({model.name}; no four-leaf correction)", model)]
    a = model.params["correction_a"]
    before = model.with_params(correction_a=0.0)
    if a == 0.0:
        return [(f"model ({model.name}, four-leaf correction off: a = 0)", before)]
    return [("before: four-leaf correction off (a = 0)", before),
            (f"after: four-leaf correction a = {a:.3g}, b = {model.params['correction_b']:.3g}, "
             f"c = {model.params['correction_c']:.3g}", model)]


def plot_orientation(data: _Data, model, path: Path) -> Path | str:
    """Measured and modelled specular-plane BRDF around the orientation circle (seed Figs. 17, 24)."""
    if not data.specular.any():
        return "no specular-plane samples (capture with --plan specular)"
    rows = _kes_before_after(model, data)
    if not rows:
        return "no model, and the capture's specular-plane samples do not give all four KES curves"
    psi_line = np.linspace(0.0, 360.0, 721)
    fig = _figure(3.0 * len(DEVIATIONS_DEG) + 0.9, 3.4 * len(rows) + 0.7)
    subfigs = np.atleast_1d(fig.subfigures(len(rows), 1))
    for sub, (title, m) in zip(subfigs, rows):
        sub.supylabel(title.replace(": ", ":\n", 1), fontsize=9)
        axes = sub.subplots(1, len(DEVIATIONS_DEG), subplot_kw={"projection": "polar"})
        for ax, dev in zip(axes, DEVIATIONS_DEG):
            line = _model_rho(m, *_specular_pose(psi_line, np.full_like(psi_line, dev)))
            ax.plot(np.radians(psi_line), line, "-", lw=1.3, color="#d62728", label="model")
            at = data.specular & (np.abs(data.deviation - dev) <= DEVIATION_TOL_DEG)
            if at.any():
                psi = np.radians(data.phi_i[at])
                ax.plot(psi, data.rho[at], "o", ms=4, mfc="none", color="#1f77b4", label="measured")
                ax.plot(psi + np.pi, data.rho[at], "o", ms=3, mfc="none", color="#1f77b4", alpha=0.45,
                        label="measured, turned 180° (the weave's symmetry)")
                err = _model_rho(m, data.wi[at], data.wo[at]) - data.rho[at]
                rel = math.sqrt(np.mean(err ** 2) / max(np.mean(data.rho[at] ** 2), 1e-300))
                ax.text(0.5, -0.14, f"{int(at.sum())} samples, relative RMS error {rel:.1%}",
                        transform=ax.transAxes, ha="center", fontsize=7)
            ax.set_title(f"deviation θo − θi = {dev:+.0f}°", fontsize=8.5)
            ax.set_thetagrids(range(0, 360, 45), [f"{a}°" for a in range(0, 360, 45)], fontsize=7)
            ax.tick_params(axis="y", labelsize=6)
            ax.set_rlabel_position(100)
    handles, labels = subfigs[0].axes[0].get_legend_handles_labels()
    if len(handles) < 3:                 # the first deviation had no samples; find a panel that had
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            if len(handles) == 3:
                break
    subfigs[-1].legend(handles, labels, loc="outside lower center", ncol=3, fontsize=7.5)
    fig.suptitle("Around the orientation circle (seed Figs. 17, 24): plane of incidence at ψ from the weft,"
                 "\nlight and camera 90° apart; radius " + VALUE_LABEL, fontsize=9.5)
    return _save(fig, path)


# --- Figs. 13-15 and 20-23 -----------------------------------------------------------------

def _group(data: _Data, azimuth: float) -> np.ndarray:
    """Samples lit from this azimuth (and the normal-incidence ones, which belong to every group)."""
    return (_angle_dist(data.phi_i, azimuth) <= AZIMUTH_TOL_DEG) | (data.theta_i < 1e-6)


def _incidence_colours(thetas):
    from matplotlib import colormaps

    cmap = colormaps["turbo"]
    return {t: cmap(0.1 + 0.8 * k / max(len(thetas) - 1, 1)) for k, t in enumerate(thetas)}


def plot_hemisphere(data: _Data, model, name: str, azimuth: float, path: Path) -> Path | str:
    """The reflectance solid for light from one azimuth, on three planes (seed Figs. 13-15, 20-21).

    Each sample sits at r * wo with r = log10(rho / SOLID_FLOOR) (0 below the
    floor): the seed draws rho itself, whose grazing peaks would squash every
    other lobe to a dot; the logarithm keeps the lobes' shapes readable.
    """
    sel = _group(data, azimuth) & ~data.specular
    if sel.sum() < MIN_GROUP_SAMPLES or not np.any(data.theta_i[sel] > 0):
        return (f"too few samples lit from the {name} (phi_i = {azimuth:g} degrees) over the hemisphere "
                "(capture with --plan full)")
    thetas = np.unique(np.round(data.theta_i[sel]))
    colours = _incidence_colours(thetas)
    rows = [("measured", data.rho[sel])]
    if model is not None:
        rows.append((f"model ({model.name})", _model_rho(model, data.wi[sel], data.wo[sel])))
    planes = (("weft", "warp", 0, 1), ("weft", "normal", 0, 2), ("warp", "normal", 1, 2))
    fig = _figure(10.0, 3.3 * len(rows) + 0.4)
    axes = np.atleast_2d(fig.subplots(len(rows), 3))
    radius = lambda rho: np.maximum(np.log10(np.maximum(rho, 1e-300) / SOLID_FLOOR), 0.0)
    lim = 1.05 * max(float(radius(r[1]).max()) for r in rows)
    for r, (title, rho) in enumerate(rows):
        pts = radius(rho)[:, None] * data.wo[sel]
        for c, (a, b, ia, ib) in enumerate(planes):
            ax = axes[r, c]
            for t in thetas:
                at = np.round(data.theta_i[sel]) == t
                ax.scatter(pts[at, ia], pts[at, ib], s=2.5, color=colours[t], lw=0,
                           label=f"θi = {t:g}°" if (r, c) == (0, 0) else None)
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim if ib != 2 else -0.05 * lim, lim)
            ax.set_aspect("equal")
            ax.set_xlabel(f"{a} component of r·ωo", fontsize=8)
            ax.set_ylabel(f"{b} component of r·ωo", fontsize=8)
            ax.set_title(f"{title}: {a}–{b} plane", fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=6.5, markerscale=3, loc="upper left")
    fig.suptitle(f"Reflected light over the hemisphere, incidence from the {name} (φi = {azimuth:g}°; seed "
                 f"Figs. 13–15" + (", 20–21)" if model is not None else ")") + f"\neach sample at r·ωo, "
                 f"r = log10(ρ / {SOLID_FLOOR:g} sr⁻¹) with ρ the " + VALUE_LABEL.replace("BRDF, ", ""),
                 fontsize=9.5)
    return _save(fig, path)


def plot_plane(data: _Data, model, path: Path) -> Path | str:
    """BRDF in the plane of incidence at incidence 30 and 45 degrees (seed Figs. 22-23)."""
    panels = []
    for name, az in INCIDENCE_GROUPS:
        lit = _group(data, az) & ~data.specular
        for ti in PLANE_INCIDENCES_DEG:
            at = lit & (np.abs(data.theta_i - ti) < 0.5)
            mirror_side = _angle_dist(data.phi_o, az + 180.0) <= AZIMUTH_TOL_DEG
            light_side = _angle_dist(data.phi_o, az) <= AZIMUTH_TOL_DEG
            at &= mirror_side | light_side | (data.theta_o < 1e-6)
            if at.sum() >= 5:
                signed = np.where(light_side[at], -data.theta_o[at], data.theta_o[at])
                panels.append((name, az, ti, signed, data.rho[at]))
    if not panels:
        return ("no samples in the plane of incidence at incidence 30 or 45 degrees "
                "(capture with --plan full)")
    fig = _figure(10.0, 3.6)
    axes = fig.subplots(1, len(INCIDENCE_GROUPS), sharey=True)
    styles = dict(zip(PLANE_INCIDENCES_DEG, ("#1f77b4", "#d62728")))
    theta_line = np.linspace(-89.0, 89.0, 357)
    for ax, (name, az) in zip(axes, INCIDENCE_GROUPS):
        for pname, paz, ti, x, y in panels:
            if pname != name:
                continue
            order = np.argsort(x)
            ax.plot(x[order], y[order], "o", ms=3, mfc="none", color=styles[ti], label=f"θi = {ti:g}° measured")
            if model is not None:
                from kescl.geometry import angles_to_dirs
                to = np.radians(np.abs(theta_line))
                po = np.where(theta_line < 0, np.radians(az), np.radians(az + 180.0))
                wi, wo = angles_to_dirs(np.full_like(to, np.radians(ti)), np.full_like(to, np.radians(az)), to, po)
                ax.plot(theta_line, _model_rho(model, wi, wo), "-", lw=1.2, color=styles[ti],
                        label=f"θi = {ti:g}° model")
        ax.set_yscale("log")
        measured = np.concatenate([p[4] for p in panels])
        positive = measured[measured > 0]
        if positive.size:     # the measured range: a model that goes to 0 must not squash it
            ax.set_ylim(positive.min() / 10.0, positive.max() * 3.0)
        ax.set_title(f"incidence from the {name} (φi = {az:g}°)", fontsize=9)
        ax.set_xlabel("viewing angle in the plane of incidence,\nθo (degrees; negative: the light's side)",
                      fontsize=8)
        ax.axvline(0, color="k", lw=0.5, alpha=0.4)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        if ax.lines:
            ax.legend(fontsize=6.5)
    axes[0].set_ylabel(VALUE_LABEL)
    fig.suptitle("In the plane of incidence (seed Figs. 22–23)", fontsize=10)
    return _save(fig, path)


def plot_error_map(data: _Data, model, path: Path) -> Path | str:
    """log10(model / measured) over the outgoing hemisphere, per incidence direction."""
    if model is None:
        return "no model was given"
    cells = []
    for name, az in INCIDENCE_GROUPS:
        lit = _group(data, az) & ~data.specular
        for ti in np.unique(np.round(data.theta_i[lit])):
            at = lit & (np.round(data.theta_i) == ti)
            if at.sum() >= MIN_GROUP_SAMPLES:
                cells.append((name, az, ti, at))
    if not cells:
        return "too few samples over the hemisphere (capture with --plan full)"
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    thetas = sorted({c[2] for c in cells})
    names = [n for n, _ in INCIDENCE_GROUPS if any(c[0] == n for c in cells)]
    fig = _figure(1.75 * len(thetas) + 1.2, 1.85 * len(names) + 0.8)
    axes = np.atleast_2d(fig.subplots(len(names), len(thetas), squeeze=False))
    norm, cmap = Normalize(-ERROR_CLIP, ERROR_CLIP), colormaps["RdBu_r"]
    ring = np.linspace(0, 2 * np.pi, 200)
    for ax in axes.ravel():
        ax.set_axis_off()
    for name, az, ti, at in cells:
        ax = axes[names.index(name), thetas.index(ti)]
        ax.set_axis_on()
        m = _model_rho(model, data.wi[at], data.wo[at])
        err = np.log10(np.maximum(m, ERROR_FLOOR) / np.maximum(data.rho[at], ERROR_FLOOR))
        x, y = data.wo[at, 0], data.wo[at, 1]
        ax.scatter(x, y, c=np.clip(err, -ERROR_CLIP, ERROR_CLIP), s=5, lw=0, cmap=cmap, norm=norm)
        ax.plot(np.cos(ring), np.sin(ring), "k-", lw=0.5)
        ax.plot(*(math.sin(math.radians(ti)) * np.array([-math.cos(math.radians(az)),
                                                           -math.sin(math.radians(az))])), "k+", ms=6)
        ax.set_aspect("equal")
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_xticks([-1, 0, 1])
        ax.set_yticks([-1, 0, 1])
        ax.tick_params(labelsize=6)
        rms = math.sqrt(float(np.mean(err ** 2)))
        ax.set_title(f"{name}, θi = {ti:g}°\nRMS {rms:.2f} decades", fontsize=7.5)
    for ax in axes[-1]:
        ax.set_xlabel("weft: sin θo cos φo", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("warp: sin θo sin φo", fontsize=7)
    from matplotlib.cm import ScalarMappable
    bar = fig.colorbar(ScalarMappable(norm, cmap), ax=axes, shrink=0.8)
    bar.set_label(f"log10(model / measured), both floored at {ERROR_FLOOR:g} 1/sr (+: the model is brighter)",
                  fontsize=7.5)
    fig.suptitle(f"Model error over the outgoing hemisphere ({model.name}); + marks the mirror "
                 "direction", fontsize=9)
    return _save(fig, path)


# --- all of them ----------------------------------------------------------------------------

def make_plots(capture, model=None, out_dir=".", skipped: list | None = None) -> list[Path]:
    """Write the figures the captures support into out_dir; returns their paths.

    capture: a Capture or a list of them (e.g. a specular and a full capture);
    model: a fitted Model or None (measured data only). If ``skipped`` is a
    list, (figure, reason) is appended for each figure the data cannot make.
    """
    out = Path(out_dir)
    data = _gather(capture)
    jobs = [("specular.png", lambda p: plot_specular(data, model, p)),
            ("orientation.png", lambda p: plot_orientation(data, model, p))]
    jobs += [(f"hemisphere-{name}.png", lambda p, n=name, a=az: plot_hemisphere(data, model, n, a, p))
             for name, az in INCIDENCE_GROUPS]
    jobs += [("plane.png", lambda p: plot_plane(data, model, p)),
             ("error-map.png", lambda p: plot_error_map(data, model, p))]
    written = []
    for name, job in jobs:
        result = job(out / name)
        if isinstance(result, Path):
            written.append(result)
        elif skipped is not None:
            skipped.append((name, result))
    if not written:
        raise KesclError("the captures hold neither specular-plane nor full-hemisphere samples, so no "
                         "figure can be drawn; capture with --plan specular or --plan full.")
    return written
