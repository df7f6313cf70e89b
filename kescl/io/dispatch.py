"""From a model or a table to a file in any registered format: what ``kescl tabulate``
and ``kescl convert`` do, dispatched through kescl.io.registry.

A conversion that would lose information is refused unless the option that
accepts the loss is given, and the report says what was lost:

* anisotropic -> isotropic averages over the fabric rotation phi_h (``isotropize``);
* float64 MERL values that float32 cannot hold exactly -> EXR (``allow_rounding``);
* half pixels are rounding by request and are reported as such.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.io import registry
from kescl.io.registry import ANISO, ISO, WriteOptions
from kescl.tables import (DEFAULT_PHI_H_BINS, LOWER_EDGE, AnisoTable, aniso_bin_centers, aniso_interpolation,
                          anisotropize, check_sampling, isotropize, table_brdf)

EXR_CONTAINERS = ("exr", "slices")  # float32 pixels


def _float32_exact(rgb: np.ndarray) -> bool:
    """True when float32 holds every value to within the float64 rounding of a MERL read."""
    r32 = rgb.astype(np.float32).astype(np.float64)
    return bool(np.all(np.abs(r32 - rgb) <= 4.0 * np.spacing(np.abs(rgb))))


def convert(src: str | os.PathLike, dst: str | os.PathLike, to: str | None = None, *,
            isotropize_ok: bool = False, allow_rounding: bool = False, pixel_type: str = "float",
            compression: str = "zip", phi_h_bins: int = DEFAULT_PHI_H_BINS,
            phi_d_deg=(90.0,), phi_h_deg=(0.0, 45.0, 90.0, 135.0),
            nonstandard_size: bool = False) -> str:
    """Convert table ``src`` to ``dst`` (format by ``to`` or suffix); returns a one-line report."""
    src, dst = Path(src), Path(dst)
    out = registry.for_output(dst, to, option="--to")
    if src.resolve() == dst.resolve():
        raise KesclError(f"{dst}: the output would overwrite the input; choose another name.")
    table = registry.read_table(src)
    aniso_in = isinstance(table, AnisoTable)
    if out.write_brdf:  # a format that samples the BRDF where it needs it: the table's lookup
        out.write_brdf(dst, table_brdf(table), ANISO if aniso_in else ISO, f"kescl table {src.name}")
        return (f"wrote {dst} ({out.name}, {'anisotropic' if aniso_in else 'isotropic'}) from {src} "
                f"({ANISO if aniso_in else ISO} table, read by "
                f"{aniso_interpolation(table.sampling) if aniso_in else 'nearest-bin'} lookup)")
    kind = ANISO if aniso_in else ISO
    notes = []

    if kind not in out.holds:  # the only one-kind formats today: MERL (iso) and aniso (4D)
        if aniso_in:
            if not isotropize_ok:
                raise KesclError(f"{src} is anisotropic and a {out.title} is isotropic: converting "
                                 "averages the BRDF over the fabric's rotation phi_h, losing the "
                                 "anisotropy; add --isotropize to accept that.")
            n_phi_h, lower = table.shape[1], table.sampling == LOWER_EDGE
            table = isotropize(table)
            notes.append(f"averaged over {n_phi_h} phi_h bins")
            if lower:
                notes.append("resampled from the bins' lower edges to the MERL bin centres by "
                             "MoonRay's linear interpolation")
        else:
            geometric = aniso_bin_centers((table.shape[0], 1) + table.shape[1:])
            mask = geo.above_horizon_mask(geometric[0], geometric[2], geometric[3])
            marked = int((mask & ~table.valid).sum())
            table = anisotropize(table, phi_h_bins)
            notes.append(f"the isotropic table repeated over {phi_h_bins} phi_h bins")
            if marked:
                notes.append(f"{marked:,} cells the source marks invalid above the horizon hold 0")
    if out.name in EXR_CONTAINERS and pixel_type == "float" and not aniso_in:
        if not _float32_exact(table.rgb[table.valid]):
            if not allow_rounding:
                raise KesclError(f"{src} holds float64 values that float32 EXR pixels cannot hold "
                                 "exactly; add --allow-rounding to round them to float32.")
            notes.append("float64 values rounded to float32")
    if out.name in EXR_CONTAINERS and pixel_type == "half":
        notes.append("values rounded to half")

    opts = WriteOptions(pixel_type=pixel_type, compression=compression,
                        nonstandard_size=nonstandard_size, phi_d_deg=tuple(phi_d_deg),
                        phi_h_deg=tuple(phi_h_deg))
    out.write(dst, table, opts)
    notes += opts.notes
    shape = "x".join(map(str, table.shape))
    report = f"wrote {dst} ({out.name}, {shape}) from {src} ({kind})"
    return report + (": " + ", ".join(notes) if notes else "")


def parse_shape(text: str | None, n: int, what: str):
    """'90,360,90,180' -> (90, 360, 90, 180); None -> None."""
    if text is None:
        return None
    try:
        dims = tuple(int(x) for x in str(text).replace("x", ",").split(","))
    except ValueError:
        raise KesclError(f"--shape '{text}' is not {n} comma-separated integers.") from None
    if len(dims) != n:
        raise KesclError(f"--shape for {what} takes {n} integers, got {len(dims)} ('{text}').")
    return dims


def tabulation_for(path: str | os.PathLike, name: str | None = None):
    """(format, table kind) that ``tabulate -o path [--format name]`` writes."""
    choices = registry.tabulations()
    if name is None:
        fmt = registry.for_output(path, None, option="--format")
        return fmt, fmt.holds[0]
    if name not in choices:
        raise KesclError(f"tabulate writes {', '.join(choices)}, not '{name}'.")
    fmt, kind = choices[name]
    registry.for_output(path, fmt.name, option="--format")  # the extension must match
    return fmt, kind


def tabulate_model(model, path: str | os.PathLike, fmt: str | None = None, *, shape=None,
                   azimuths: int | None = None, precision: str = "float32", reciprocal: bool = True,
                   pixel_type: str = "float", compression: str = "zip", nonstandard_size: bool = False,
                   sampling: str = LOWER_EDGE, show_progress: bool = True, iso_table=None) -> str:
    """Tabulate ``model`` into ``path`` as tabulation ``fmt`` (default: by suffix); returns a report.

    Isotropic kinds are the rotation average over ``azimuths`` turns (pass
    ``iso_table`` to reuse one already computed); anisotropic kinds stream the
    4D table slab by slab to formats that take slabs, and build it in memory
    for the others (mind the size at full resolution), sampled where ``sampling``
    says (MoonRay's lower edges by default).
    """
    from kescl.tabulate import rotations_for, tabulate_iso
    from kescl.tabulate_aniso import MOONRAY_SHAPE, iter_slabs, symmetry_savings, tabulate_aniso

    out, kind = tabulation_for(path, fmt)
    opts = WriteOptions(pixel_type=pixel_type, compression=compression,
                        nonstandard_size=nonstandard_size, sampling=check_sampling(sampling))
    if out.write_brdf:  # azimuths None: as many rotations as the model's lobe needs
        azimuths = azimuths or rotations_for(model)
        out.write_brdf(path, model_brdf(model, kind == ISO, azimuths, precision), kind,
                       f"kescl model {model.name}")
        return (f"wrote {path} ({out.name}, {kind}, sampled from model '{model.name}'"
                + (f", {azimuths} rotations averaged)" if kind == ISO else ")"))
    if kind == ISO:
        iso_shape = tuple(shape or geo.MERL_SHAPE)
        if out.precheck:
            out.precheck(path, iso_shape, True, opts)  # refuse before computing anything
        table = iso_table if iso_table is not None and shape is None else tabulate_iso(
            model, azimuths, precision, shape=iso_shape, show_progress=show_progress)
        out.write(path, table, opts)
        return (f"wrote {path} ({out.name}, isotropic {'x'.join(map(str, table.shape))}, "
                f"{int(table.valid.sum()):,} cells above the horizon, {table.meta['n_azimuth']} rotations "
                "averaged)")
    shape = tuple(shape or MOONRAY_SHAPE)
    if out.precheck:
        out.precheck(path, shape, reciprocal, opts)
    if out.write_slabs:
        out.write_slabs(path, shape, reciprocal, iter_slabs(model, shape, reciprocal, precision,
                                                              show_progress, sampling), opts)
    else:
        out.write(path, tabulate_aniso(model, shape, reciprocal, precision, show_progress, sampling),
                  opts)
    stats = symmetry_savings(model, shape, reciprocal, sampling)
    return (f"wrote {path} ({out.name}, anisotropic {'x'.join(map(str, shape))} sampled at bin "
            f"{'lower edges' if sampling == LOWER_EDGE else 'centres'}, "
            f"{stats['computed']:,} of {stats['cells']:,} cells computed "
            f"({100 * stats['fraction']:.1f}%), the rest by symmetry or below the horizon)")


def model_brdf(model, isotropic: bool = False, azimuths: int = 64, precision: str = "float64"):
    """f(wi, wo) -> (N, 3) of a model by its OpenCL kernel; isotropic: the average over
    ``azimuths`` fabric rotations in [0, pi) (a weave is unchanged by a half turn)."""
    from kescl.cl.evaluate import evaluate
    from kescl.tabulate import azimuth_angles

    def f(wi, wo):
        return evaluate(model, wi, wo, precision)

    if not isotropic:
        return f

    def f_iso(wi, wo):
        total = np.zeros((len(wi), 3))
        for a in azimuth_angles(azimuths):
            c, s = np.cos(a), np.sin(a)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            total += f(wi @ rot.T, wo @ rot.T)
        return total / azimuths

    return f_iso


def table_paths(out_dir, stem: str, kinds) -> dict:
    """{name: out_dir/<file name>} of the tables write_tables makes, known before writing them
    (so a command can check its outputs first)."""
    choices = registry.tabulations()
    unknown = [k for k in kinds if k not in choices]
    if unknown:
        raise KesclError(f"unknown table kind(s) {', '.join(unknown)}; choose from {', '.join(choices)}.")
    return {k: Path(out_dir) / choices[k][0].output_name(stem, choices[k][1]) for k in kinds}


def write_tables(model, out_dir: str | os.PathLike, stem: str, kinds=("merl", "exr"), *,
                 aniso_shape=None, azimuths: int | None = None, show_progress: bool = False) -> dict:
    """Tabulate ``model`` into ``out_dir`` once per tabulation name in ``kinds``; {name: path}.

    File names come from the registry (stem.binary, stem.exr, stem-aniso.exr, ...);
    the isotropic kinds share one tabulation.
    """
    from kescl.tabulate import tabulate_iso

    choices = registry.tabulations()
    paths = table_paths(out_dir, stem, kinds)
    iso = None
    if any(choices[k][1] == ISO for k in kinds):
        iso = tabulate_iso(model, azimuths, show_progress=show_progress)
    for k in kinds:
        fmt, kind = choices[k]
        tabulate_model(model, paths[k], k, shape=aniso_shape if kind == ANISO else None,
                       iso_table=iso, show_progress=show_progress)
    return paths


# --- any readable file into a capture (for `kescl fit`) --------------------------------------

CAPTURE_THETA_MAX = np.radians(80.0)
CAPTURE_INCIDENCE_DEG = (5.0, 20.0, 35.0, 50.0, 65.0, 80.0)
CAPTURE_AZIMUTHS_DEG = (0.0, 45.0, 90.0, 135.0)
CAPTURE_VIEWS = 160


def _views(n: int = CAPTURE_VIEWS, theta_max: float = CAPTURE_THETA_MAX) -> np.ndarray:
    """n view directions on a Fibonacci spiral over the cap within theta_max of the normal."""
    k = np.arange(n) + 0.5
    z = 1.0 - k / n * (1.0 - np.cos(theta_max))
    a = k * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def to_capture(src: str | os.PathLike, out: str | os.PathLike):
    """Read any file the registry reads (a measured BRDF or a table) into a capture file:
    incidence where the file is exact if it says so (``capture_directions``), else rings at
    5..80 degrees and four fabric azimuths, times CAPTURE_VIEWS views; pairs with a value in
    every channel are kept. Returns the Capture."""
    from kescl import geometry as g
    from kescl.capture.file import Capture, utc_now, write_capture
    from kescl.fileio import sha256_file

    src = Path(src)
    fmt = registry.detect(src)
    if fmt.read_brdf:
        source = fmt.read_brdf(src)
        brdf = source.reference
        incidence = source.capture_directions() if hasattr(source, "capture_directions") else None
    else:
        brdf = table_brdf(registry.read_table(src))
        incidence = None
    if incidence is None:
        t, p = np.meshgrid(np.radians(CAPTURE_INCIDENCE_DEG), np.radians(CAPTURE_AZIMUTHS_DEG))
        incidence = g.sph_to_vec(t.ravel(), p.ravel())
    views = _views()
    wi, wo = np.repeat(incidence, len(views), axis=0), np.tile(views, (len(incidence), 1))
    f = np.asarray(brdf(wi, wo), dtype=np.float64)
    keep = np.all(f > 0, axis=1) & np.all(np.isfinite(f), axis=1)
    if not keep.any():
        raise KesclError(f"{src}: the file reflects nothing at the capture directions.")
    (ti, pi_), (to, po) = (np.degrees(g.vec_to_sph(w[keep])) for w in (wi, wo))
    meta = {"source": {"kind": fmt.name, "file": src.name, "sha256": sha256_file(src)},
            "channels": 3, "created": utc_now()}
    cap = Capture(meta=meta, theta_i=ti, phi_i=pi_, theta_o=to, phi_o=po, value=f[keep])
    write_capture(out, cap)
    return cap
