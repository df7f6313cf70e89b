"""The RGL measured-BRDF tensor format (spec: formats/rgl.md).

The format of Dupuy & Jakob, "An Adaptive Parameterization for Efficient
Material Acquisition and Rendering" (SIGGRAPH Asia 2018), which Mitsuba 3's
``measured`` BSDF and pbrt-v4's ``measured`` material render: a Mitsuba
tensor file (magic ``tensor_file\\0``, named n-dimensional fields) holding

* ``ndf`` D(m) and ``sigma`` (projected area) sigma(w) on grids over the unit
  square (u_theta, u_phi), theta = u^2 pi/2, phi = (2u - 1) pi;
* ``vndf``: per incidence node (phi_i, theta_i), the visible-normal density
  over (u_theta, u_phi) of m, a piecewise-bilinear 2D distribution whose
  inverse CDF warps the unit square ("sample space") onto the half vectors;
* ``rgb`` (3 channels) and ``luminance`` on a regular grid of sample space:
  the BRDF where the warp sends each node, divided by D(m) / (4 sigma(wi))
  (``jacobian`` = 1), so a renderer evaluates f cos(theta_o) =
  rgb(invert(u_m)) D(m) / (4 sigma(wi)).

kescl writes it from any BRDF (a model or a table lookup) by evaluating it
where the warp puts each node, and reads it back (an RGL database download,
say) into a BRDF it can evaluate, and from there into a capture for
``kescl fit``. The warp is Mitsuba's ``Marginal2D`` (continuous) reimplemented
in NumPy: :class:`Warp2D`. The container is :mod:`kescl.io.tensor_file`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from kescl.errors import KesclError
from kescl.io.header import starts_with
from kescl.io.tensor_file import MAGIC, read_tensor_file, write_tensor_file

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # linear sRGB (Rec. 709) luminance weights

# What kescl writes (RGL's own files use 32 x 32 sample grids and 6-12 incidence nodes).
THETA_I_NODES = 16
PHI_I_NODES_ANISO = 25     # every 15 degrees over [-180, 180], both ends
SAMPLE_RES = 48            # rgb / luminance grid in sample space
VNDF_RES = 64              # vndf grid over (u_theta, u_phi) of m
NDF_RES = 64               # ndf / sigma grids
QUAD_RES = 192             # quadrature grid for sigma
THETA_I_MAX = np.radians(88.0)
NDF_FLOOR = 1e-4           # relative to the NDF's peak: keeps rgb = f / D finite at grazing m


# --- the format ---------------------------------------------------------------------------

def sniff(path: Path) -> bool:
    return starts_with(path, MAGIC)


# --- the parameterisation -----------------------------------------------------------------

def u2theta(u):
    return np.square(u) * (0.5 * np.pi)


def theta2u(theta):
    return np.sqrt(np.maximum(theta, 0.0) * (2.0 / np.pi))


def u2phi(u):
    return (2.0 * u - 1.0) * np.pi


def phi2u(phi):
    return (phi + np.pi) / (2.0 * np.pi)


def elevation(d):
    """Mitsuba's stable polar angle of unit vectors (..., 3)."""
    dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 2] - 1.0) ** 2)
    return 2.0 * np.arcsin(np.clip(0.5 * dist, 0.0, 1.0))


def sph(theta, phi):
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def u_grid(res_x: int, res_y: int):
    """(u_theta, u_phi) of a (res_y, res_x) node grid over the unit square, both (res_y, res_x)."""
    ux, uy = np.linspace(0.0, 1.0, res_x), np.linspace(0.0, 1.0, res_y)
    return np.meshgrid(ux, uy)


def bilinear(data: np.ndarray, x, y) -> np.ndarray:
    """Bilinear interpolation of node values data[..., y, x] over the unit square at (x, y)."""
    ny, nx = data.shape[-2:]
    fx, fy = np.clip(x, 0, 1) * (nx - 1), np.clip(y, 0, 1) * (ny - 1)
    i, j = np.minimum(fx.astype(np.int64), nx - 2), np.minimum(fy.astype(np.int64), ny - 2)
    tx, ty = fx - i, fy - j
    v00, v10 = data[..., j, i], data[..., j, i + 1]
    v01, v11 = data[..., j + 1, i], data[..., j + 1, i + 1]
    return (1 - ty) * ((1 - tx) * v00 + tx * v10) + ty * ((1 - tx) * v01 + tx * v11)


def _solve_segment(target, d0, d1, h):
    """t in [0, 1] with h (d0 t + (d1 - d0) t^2 / 2) = target: inverse CDF of a linear density."""
    a = 0.5 * (d1 - d0) * h
    b = d0 * h
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(b * b + 4.0 * a * target, 0.0))
        quad = 2.0 * target / (b + disc)          # stable root of a t^2 + b t - target
        lin = np.where(b > 0, target / b, 0.0)
    t = np.where(np.abs(a) > 1e-12 * np.maximum(np.abs(b), 1e-300), quad, lin)
    return np.clip(np.nan_to_num(t), 0.0, 1.0)


class Warp2D:
    """Mitsuba's continuous Marginal2D on one slice: a piecewise-bilinear density given at the
    nodes of a (ny, nx) grid over the unit square; rows (y) are drawn from the marginal first,
    then x from the conditional, as Mitsuba does."""

    def __init__(self, data: np.ndarray):
        d = np.asarray(data, dtype=np.float64)
        self.d = d
        self.ny, self.nx = d.shape
        self.hx, self.hy = 1.0 / (self.nx - 1), 1.0 / (self.ny - 1)
        self.cond = np.concatenate([np.zeros((self.ny, 1)),
                                    np.cumsum(0.5 * self.hx * (d[:, 1:] + d[:, :-1]), axis=1)], axis=1)
        rows = self.cond[:, -1]
        self.rows = rows
        self.marg = np.concatenate([[0.0], np.cumsum(0.5 * self.hy * (rows[1:] + rows[:-1]))])
        self.total = self.marg[-1]
        if not self.total > 0:
            raise KesclError("an RGL warp slice has no positive value.")

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Points (N, 2) = (x, y) the uniform samples s (N, 2) warp to."""
        sx, sy = s[:, 0], s[:, 1]
        target = sy * self.total
        j = np.clip(np.searchsorted(self.marg, target, side="right") - 1, 0, self.ny - 2)
        ty = _solve_segment(target - self.marg[j], self.rows[j], self.rows[j + 1], self.hy)
        cdf = (1 - ty)[:, None] * self.cond[j] + ty[:, None] * self.cond[j + 1]   # (N, nx)
        row = (1 - ty)[:, None] * self.d[j] + ty[:, None] * self.d[j + 1]
        target_x = sx * cdf[:, -1]
        i = np.clip((cdf < target_x[:, None]).sum(axis=1) - 1, 0, self.nx - 2)
        n = np.arange(len(s))
        tx = _solve_segment(target_x - cdf[n, i], row[n, i], row[n, i + 1], self.hx)
        return np.stack([(i + tx) * self.hx, (j + ty) * self.hy], axis=1)

    def invert(self, p: np.ndarray) -> np.ndarray:
        """The uniform samples (N, 2) that warp to points p (N, 2): the CDFs at p."""
        x, y = np.clip(p[:, 0], 0, 1), np.clip(p[:, 1], 0, 1)
        fy = y / self.hy
        j = np.minimum(fy.astype(np.int64), self.ny - 2)
        ty = fy - j
        r0, r1 = self.rows[j], self.rows[j + 1]
        sy = (self.marg[j] + self.hy * (r0 * ty + 0.5 * (r1 - r0) * ty * ty)) / self.total
        fx = x / self.hx
        i = np.minimum(fx.astype(np.int64), self.nx - 2)
        tx = fx - i
        d0 = (1 - ty) * self.d[j, i] + ty * self.d[j + 1, i]
        d1 = (1 - ty) * self.d[j, i + 1] + ty * self.d[j + 1, i + 1]
        c = (1 - ty) * self.cond[j, i] + ty * self.cond[j + 1, i]
        row_total = (1 - ty) * r0 + ty * r1
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = np.where(row_total > 0, (c + self.hx * (d0 * tx + 0.5 * (d1 - d0) * tx * tx))
                          / row_total, 0.0)
        return np.stack([sx, sy], axis=1)

    def pdf(self, p: np.ndarray) -> np.ndarray:
        return bilinear(self.d, p[:, 0], p[:, 1]) / self.total


# --- writing ---------------------------------------------------------------------------------

def _ndf(brdf: Callable, isotropic: bool):
    """D(m) on the NDF grid and on the quadrature grid, from the BRDF's retro-reflection:
    for a microfacet BRDF f(m, m) cos^2 theta_m is F G D / 4, so D is taken as that (its
    luminance), floored, and normalised so that the integral of D(m) cos theta_m is 1."""
    def retro(theta, phi):
        m = sph(theta, phi).reshape(-1, 3)
        value = np.asarray(brdf(m, m), dtype=np.float64) @ LUMINANCE
        return np.maximum(value, 0.0).reshape(np.shape(theta)) * np.cos(theta) ** 2

    # quadrature grid: midpoints in (u_theta, u_phi); d omega = sin(theta) (pi u) (2 pi) du dv
    q = (np.arange(QUAD_RES) + 0.5) / QUAD_RES
    qu, qv = np.meshgrid(q, q)
    q_theta, q_phi = u2theta(qu), u2phi(qv)
    d_quad = retro(q_theta, q_phi)
    weight = np.sin(q_theta) * (np.pi * qu) * (2.0 * np.pi) / QUAD_RES ** 2
    floor = NDF_FLOOR * d_quad.max()
    if not floor > 0:
        raise KesclError("the BRDF reflects nothing back towards the light (f(m, m) = 0 for every "
                         "m), so no microfacet distribution can be made for the RGL format.")
    d_quad = np.maximum(d_quad, floor)
    norm = float(np.sum(d_quad * np.cos(q_theta) * weight))
    ux, uy = u_grid(NDF_RES, NDF_RES)
    ndf = np.maximum(retro(u2theta(ux), u2phi(uy)), floor) / norm
    if isotropic:  # D depends on theta_m alone: average the azimuths away
        ndf = np.broadcast_to(ndf.mean(axis=0, keepdims=True), ndf.shape).copy()
        d_quad = np.broadcast_to(d_quad.mean(axis=0, keepdims=True), d_quad.shape)
    m_quad = sph(q_theta, q_phi).reshape(-1, 3)
    return ndf, d_quad.reshape(-1) / norm, m_quad, weight.reshape(-1)


def _sigma(w: np.ndarray, d_quad, m_quad, weight) -> np.ndarray:
    """Projected area sigma(w) = integral of max(0, w.m) D(m) d omega_m, for w (N, 3)."""
    out = np.empty(len(w))
    for start in range(0, len(w), 256):
        dots = np.maximum(w[start:start + 256] @ m_quad.T, 0.0)
        out[start:start + 256] = dots @ (d_quad * weight)
    return out


def write_rgl(path: str | os.PathLike, brdf: Callable, isotropic: bool, description: str, *,
              theta_i_nodes: int = THETA_I_NODES, phi_i_nodes: int = PHI_I_NODES_ANISO,
              sample_res: int = SAMPLE_RES, vndf_res: int = VNDF_RES) -> dict:
    """Tabulate ``brdf(wi, wo) -> (N, 3)`` (1/sr, fabric frame) into an RGL tensor file.

    ``isotropic`` writes one phi_i node and half vectors relative to phi_i;
    otherwise phi_i has ``phi_i_nodes`` nodes over [-pi, pi] and half vectors
    are absolute (the fabric's azimuth matters). Returns the sizes.
    """
    ndf, d_quad, m_quad, weight = _ndf(brdf, isotropic)
    ux, uy = u_grid(NDF_RES, NDF_RES)
    sigma = _sigma(sph(u2theta(ux), u2phi(uy)).reshape(-1, 3), d_quad, m_quad, weight).reshape(ux.shape)

    theta_i = np.linspace(0.0, THETA_I_MAX, theta_i_nodes)
    phi_i = np.array([0.0]) if isotropic else np.linspace(-np.pi, np.pi, phi_i_nodes)
    vx, vy = u_grid(vndf_res, vndf_res)
    v_theta, v_phi_rel = u2theta(vx), u2phi(vy)
    sx, sy = u_grid(sample_res, sample_res)
    samples = np.stack([sx.ravel(), sy.ravel()], axis=1)
    shape_i = (len(phi_i), len(theta_i))
    vndf = np.empty(shape_i + (vndf_res, vndf_res), np.float32)
    rgb = np.empty(shape_i + (3, sample_res, sample_res), np.float32)
    lum = np.empty(shape_i + (sample_res, sample_res), np.float32)
    nodes = []  # per incidence node: wi, sigma(wi), the warped wo and D(m) of every sample node
    for a, p_i in enumerate(phi_i):
        for b, t_i in enumerate(theta_i):
            wi = sph(t_i, p_i)
            s_wi = float(_sigma(wi[None], d_quad, m_quad, weight)[0])
            phi_m = v_phi_rel + (p_i if isotropic else 0.0)
            m = sph(v_theta, phi_m)
            d_m = bilinear(ndf, theta2u(v_theta), phi2u(np.angle(np.exp(1j * phi_m))))
            vndf[a, b] = np.maximum(m @ wi, 0.0) * d_m / s_wi * (2.0 * np.pi ** 2) * vx * np.sin(v_theta)
            u_m = Warp2D(vndf[a, b]).sample(samples)
            phi_m = u2phi(u_m[:, 1]) + (p_i if isotropic else 0.0)
            m = sph(u2theta(u_m[:, 0]), phi_m)
            wo = 2.0 * (m @ wi)[:, None] * m - wi
            nodes.append((a, b, wi, s_wi, wo, bilinear(ndf, u_m[:, 0], phi2u(np.angle(np.exp(1j * phi_m))))))
    # one BRDF call for every node: a kernel launch per node would cost more than the work
    wi_all = np.concatenate([np.repeat(n[2][None], len(n[4]), 0) for n in nodes])
    wo_all = np.concatenate([n[4] for n in nodes])
    up = wo_all[:, 2] > 0
    f_all = np.zeros((len(wo_all), 3))
    f_all[up] = np.asarray(brdf(wi_all[up], wo_all[up]), dtype=np.float64)
    for n, (a, b, wi, s_wi, wo, d_m) in enumerate(nodes):
        f = f_all[n * len(samples):(n + 1) * len(samples)]
        spec = f * np.maximum(wo[:, 2], 0.0)[:, None] * (4.0 * s_wi) / d_m[:, None]
        rgb[a, b] = spec.T.reshape(3, sample_res, sample_res)
        lum[a, b] = (spec @ LUMINANCE).reshape(sample_res, sample_res)
    if not (np.all(np.isfinite(rgb)) and np.all(rgb >= 0)):
        raise KesclError(f"{path}: the BRDF gave non-finite or negative values; nothing was written.")
    # a slice with no light at all (grazing theta_i of a dark BRDF) still needs a samplable map
    flat = lum.reshape(shape_i + (-1,)).max(axis=-1) <= 0
    lum[flat] = 1.0
    write_tensor_file(path, {
        "description": description,
        "theta_i": theta_i.astype(np.float32), "phi_i": phi_i.astype(np.float32),
        "ndf": ndf.astype(np.float32), "sigma": sigma.astype(np.float32),
        "vndf": vndf, "luminance": lum, "rgb": rgb,
        "jacobian": np.array([1], np.uint8),
    })
    return {"theta_i": len(theta_i), "phi_i": len(phi_i), "samples": sample_res}


# --- reading ---------------------------------------------------------------------------------

class RglBRDF:
    """An RGL file as a BRDF (1/sr): Mitsuba's eval at the incidence nodes, blended linearly
    between them in (phi_i, theta_i) as its parameter interpolation does."""

    def __init__(self, fields: dict, where: str):
        self.where = where
        self.theta_i = fields["theta_i"].astype(np.float64)
        self.phi_i = fields["phi_i"].astype(np.float64)
        self.ndf = fields["ndf"].astype(np.float64)
        self.sigma = fields["sigma"].astype(np.float64)
        self.spec = fields["rgb"].astype(np.float64)
        self.jacobian = bool(fields["jacobian"][0])
        self.isotropic = len(self.phi_i) <= 2
        self.reduction = 1 if self.isotropic else int(round(2 * np.pi / (self.phi_i[-1] - self.phi_i[0])))
        self.warps = [[Warp2D(fields["vndf"][a, b]) for b in range(len(self.theta_i))]
                      for a in range(len(self.phi_i))]
        self.description = bytes(fields["description"]).decode("utf-8", "replace")

    def _node_eval(self, a: int, b: int, wi, wo) -> np.ndarray:
        """f cos(theta_o) at incidence node (a, b) for pairs whose wi is treated as the node's."""
        m = wi + wo
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        theta_m, phi_m = elevation(m), np.arctan2(m[:, 1], m[:, 0])
        phi_wi = np.arctan2(wi[:, 1], wi[:, 0])
        u_m = np.stack([theta2u(theta_m), phi2u(phi_m - phi_wi if self.isotropic else phi_m)], axis=1)
        u_m[:, 1] -= np.floor(u_m[:, 1])
        s = self.warps[a][b].invert(u_m)
        spec = bilinear(self.spec[a, b], s[:, 0], s[:, 1]).T          # (N, 3)
        if self.jacobian:
            u_wi = np.stack([theta2u(elevation(wi)), phi2u(phi_wi)], axis=1)
            spec = spec * (bilinear(self.ndf, u_m[:, 0], u_m[:, 1])
                           / (4.0 * bilinear(self.sigma, u_wi[:, 0], u_wi[:, 1])))[:, None]
        return spec

    def capture_directions(self, theta_max=np.radians(80.0)):
        """Where a capture reads the file: its incidence nodes up to theta_max (there it is exact,
        no blending between nodes), at each phi_i node (an isotropic file: four fabric azimuths)."""
        theta = self.theta_i[self.theta_i <= theta_max + 1e-9]
        phis = np.radians([0.0, 45.0, 90.0, 135.0]) if self.isotropic else self.phi_i
        if not self.isotropic and np.isclose(phis[-1] - phis[0], 2 * np.pi):
            phis = phis[:-1]  # -pi and pi are one direction
        t, p = np.meshgrid(theta, phis)
        return sph(t.ravel(), p.ravel())

    def reference(self, wi, wo) -> np.ndarray:
        """The BRDF f (N, 3) in 1/sr at unit direction pairs, 0 below the horizon."""
        wi = np.array(wi, dtype=np.float64).reshape(-1, 3)
        wo = np.array(wo, dtype=np.float64).reshape(-1, 3)
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        if self.reduction >= 2:  # the file stores a wedge of phi_i; fold the pair into it
            sy = wi[:, 1]
            sx = wi[:, 0] if self.reduction == 4 else sy
            for w in (wi, wo):
                w[:, 0] = np.where(sx >= 0, -w[:, 0], w[:, 0])
                w[:, 1] = np.where(sy >= 0, -w[:, 1], w[:, 1])
        theta = elevation(wi)
        phi = np.arctan2(wi[:, 1], wi[:, 0])
        out = np.zeros((len(wi), 3))
        for (a, wa), (b, wb) in _node_pairs(self.phi_i, phi, self.theta_i, theta, self.isotropic):
            w = wa * wb
            use = up & (w > 0)
            if use.any():
                out[use] += w[use, None] * self._node_eval(a, b, wi[use], wo[use])
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(up[:, None], out / np.maximum(wo[:, 2], 1e-12)[:, None], 0.0)
        return np.maximum(f, 0.0)


def _weights(nodes: np.ndarray, x: np.ndarray):
    """[(node index, weight (N,))] of linear interpolation between nodes, clamped at the ends."""
    if len(nodes) == 1:
        return [(0, np.ones_like(x))]
    x = np.clip(x, nodes[0], nodes[-1])
    k = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, len(nodes) - 2)
    t = (x - nodes[k]) / (nodes[k + 1] - nodes[k])
    out = []
    for n in range(len(nodes)):
        out.append((n, np.where(k == n, 1 - t, 0.0) + np.where(k + 1 == n, t, 0.0)))
    return [(n, w) for n, w in out if np.any(w > 0)]


def _node_pairs(phi_nodes, phi, theta_nodes, theta, isotropic: bool):
    phis = [(0, np.ones_like(phi))] if isotropic else _weights(phi_nodes, phi)
    thetas = _weights(theta_nodes, theta)
    return [(p, t) for p in phis for t in thetas]


REQUIRED = {"theta_i": 1, "phi_i": 1, "ndf": 2, "sigma": 2, "vndf": 4, "luminance": 4, "rgb": 5,
            "description": 1, "jacobian": 1}


def read_rgl(path: str | os.PathLike) -> RglBRDF:
    """An RGL file (kescl's or the RGL database's RGB files) as a BRDF, after checking every
    field Mitsuba's measured plugin checks."""
    path = Path(path)
    fields = read_tensor_file(path)
    if "wavelengths" in fields and "rgb" not in fields:
        raise KesclError(f"{path}: a spectral RGL file (it has 'wavelengths' and 'spectra'); kescl "
                         "reads the RGB files (field 'rgb').")
    missing = [k for k in REQUIRED if k not in fields]
    if missing:
        raise KesclError(f"{path}: a tensor file without the RGL field(s) {', '.join(missing)}.")
    for k, nd in REQUIRED.items():
        if fields[k].ndim != nd:
            raise KesclError(f"{path}: field '{k}' has {fields[k].ndim} dimensions, not {nd}.")
    n_phi, n_theta = len(fields["phi_i"]), len(fields["theta_i"])
    v, lum, rgb = fields["vndf"], fields["luminance"], fields["rgb"]
    if (v.shape[:2] != (n_phi, n_theta) or lum.shape[:2] != (n_phi, n_theta)
            or rgb.shape[:3] != (n_phi, n_theta, 3) or lum.shape[2:] != rgb.shape[3:]
            or min(v.shape[2:] + rgb.shape[3:] + fields["ndf"].shape + fields["sigma"].shape) < 2):
        raise KesclError(f"{path}: the field shapes disagree (vndf {v.shape}, luminance {lum.shape}, "
                         f"rgb {rgb.shape} for {n_phi} phi_i and {n_theta} theta_i nodes).")
    for k in ("theta_i", "phi_i", "ndf", "sigma", "vndf", "luminance", "rgb"):
        if not np.all(np.isfinite(fields[k])):
            raise KesclError(f"{path}: field '{k}' holds NaN or Inf values; it is damaged.")
    for k in ("ndf", "sigma", "vndf", "rgb"):
        if np.any(fields[k] < 0):
            raise KesclError(f"{path}: field '{k}' holds negative values; it is damaged.")
    if np.any(np.diff(fields["theta_i"]) <= 0) or np.any(np.diff(fields["phi_i"]) <= 0):
        raise KesclError(f"{path}: the theta_i and phi_i nodes must increase.")
    if np.any(fields["sigma"] <= 0):
        raise KesclError(f"{path}: field 'sigma' has zero projected areas; it is damaged.")
    if fields["jacobian"].size != 1 or fields["description"].dtype != np.uint8:
        raise KesclError(f"{path}: field 'jacobian' must be one uint8 and 'description' uint8 text.")
    if n_phi > 2:  # Mitsuba folds a wedge of phi_i by its reduction, and knows 2 and 4 only
        span = float(fields["phi_i"][-1] - fields["phi_i"][0])
        if round(2 * np.pi / span) not in (1, 2, 4) or not np.isclose(2 * np.pi / span,
                                                                      round(2 * np.pi / span), rtol=1e-3):
            raise KesclError(f"{path}: the phi_i nodes span {np.degrees(span):.6g} degrees; an RGL file's "
                             "span 360, 180 or 90 degrees (Mitsuba's symmetry reduction 1, 2 or 4).")
    try:
        return RglBRDF(fields, str(path))
    except KesclError as exc:
        raise KesclError(f"{path}: {exc}") from None


def describe(path: Path) -> str:
    b = read_rgl(path)
    return "\n".join([
        f"{path}: RGL measured BRDF tensor file ({path.stat().st_size:,} bytes), "
        f"{'isotropic' if b.isotropic else 'anisotropic'}",
        f"  description: {b.description}",
        f"  incidence nodes: {len(b.theta_i)} theta_i ({np.degrees(b.theta_i[0]):.1f}..."
        f"{np.degrees(b.theta_i[-1]):.1f} deg) x {len(b.phi_i)} phi_i",
        f"  sample grid: {b.spec.shape[-1]} x {b.spec.shape[-2]}, vndf grid: "
        f"{b.warps[0][0].nx} x {b.warps[0][0].ny}, ndf {b.ndf.shape[1]} x {b.ndf.shape[0]}",
    ])
