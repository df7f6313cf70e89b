"""Frames, half/difference angles, the MERL index maps and the angles of measured samples (float64 NumPy).

Conventions (docs/architecture.md): fabric frame x = weft, y = warp, z = normal;
angles in radians; azimuth measured from the weft toward the warp. Half and
difference angles follow Rusinkiewicz exactly as the canonical MERL reader
(BRDFRead.cpp) computes them: h = normalize(wi + wo), theta_h = acos(h_z),
phi_h = atan2(h_y, h_x); d = wi rotated by -phi_h about z, then by -theta_h
about y; theta_d = acos(d_z), phi_d = atan2(d_y, d_x).
"""

from __future__ import annotations

import math

import numpy as np

HALF_PI = 0.5 * np.pi

# The canonical MERL table: 90 theta_h x 90 theta_d x 180 phi_d (phi_d folded to [0, pi)).
MERL_RES_THETA_H = 90
MERL_RES_THETA_D = 90
MERL_RES_PHI_D = 180  # the reader's BRDF_SAMPLING_RES_PHI_D is 360; tables keep half.
MERL_SHAPE = (MERL_RES_THETA_H, MERL_RES_THETA_D, MERL_RES_PHI_D)


def sph_to_vec(theta, phi) -> np.ndarray:
    """Unit vectors (..., 3) from polar angle ``theta`` and azimuth ``phi`` (radians)."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def vec_to_sph(v) -> tuple[np.ndarray, np.ndarray]:
    """(theta, phi) of vectors (..., 3); phi in (-pi, pi]. Vectors need not be unit."""
    v = np.asarray(v, dtype=np.float64)
    # atan2 of (in-plane length, z) keeps full precision near the pole, where
    # arccos(z) loses half the digits.
    theta = np.arctan2(np.hypot(v[..., 0], v[..., 1]), v[..., 2])
    phi = np.arctan2(v[..., 1], v[..., 0])
    return theta, phi


def _rot_z(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    v = np.broadcast_to(v, np.broadcast_shapes(v.shape, np.shape(c) + (3,)))
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], -1)


def _rot_y(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    v = np.broadcast_to(v, np.broadcast_shapes(v.shape, np.shape(c) + (3,)))
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]], -1)


def dirs_to_half_diff(wi, wo):
    """(theta_h, phi_h, theta_d, phi_d) of direction pairs (..., 3); phi_d in (-pi, pi]."""
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h, phi_h = vec_to_sph(h)
    d = _rot_y(_rot_z(wi, -phi_h), -theta_h)
    theta_d, phi_d = vec_to_sph(d)
    return theta_h, phi_h, theta_d, phi_d


def half_diff_to_dirs(theta_h, phi_h, theta_d, phi_d):
    """(wi, wo) unit vectors (..., 3) from half/difference angles (inverse of dirs_to_half_diff)."""
    d = sph_to_vec(theta_d, phi_d)
    wi = _rot_z(_rot_y(d, theta_h), phi_h)
    d_o = d * np.array([-1.0, -1.0, 1.0])  # wo is d mirrored through the half vector
    wo = _rot_z(_rot_y(d_o, theta_h), phi_h)
    return wi, wo


def angles_to_dirs(theta_i, phi_i, theta_o, phi_o):
    """(wi, wo) from spherical angles of incidence and view (radians)."""
    return sph_to_vec(theta_i, phi_i), sph_to_vec(theta_o, phi_o)


def angles_to_half_diff(theta_i, phi_i, theta_o, phi_o):
    """The MERL reader's std_coords_to_half_diff_coords."""
    return dirs_to_half_diff(*angles_to_dirs(theta_i, phi_i, theta_o, phi_o))


# --- MERL index maps, as the canonical reader computes them -------------------------

def merl_theta_h_index(theta_h) -> np.ndarray:
    """floor(sqrt(theta_h / (pi/2) * 90 * 90)), clamped to [0, 89]; 0 for theta_h <= 0."""
    theta_h = np.asarray(theta_h, dtype=np.float64)
    deg = theta_h / HALF_PI * MERL_RES_THETA_H
    idx = np.sqrt(np.maximum(deg * MERL_RES_THETA_H, 0.0)).astype(np.int64)
    idx = np.where(theta_h <= 0.0, 0, idx)
    return np.clip(idx, 0, MERL_RES_THETA_H - 1)


def merl_theta_d_index(theta_d) -> np.ndarray:
    """int(theta_d / (pi/2) * 90) (truncation toward zero), clamped to [0, 89]."""
    tmp = np.trunc(np.asarray(theta_d, dtype=np.float64) / HALF_PI * MERL_RES_THETA_D)
    return np.clip(tmp, 0, MERL_RES_THETA_D - 1).astype(np.int64)


def merl_phi_d_index(phi_d) -> np.ndarray:
    """phi_d folded by reciprocity (phi_d < 0 -> phi_d + pi), then int(phi_d / pi * 180), clamped."""
    phi_d = np.asarray(phi_d, dtype=np.float64)
    phi_d = np.where(phi_d < 0.0, phi_d + np.pi, phi_d)
    tmp = np.trunc(phi_d / np.pi * MERL_RES_PHI_D)
    return np.clip(tmp, 0, MERL_RES_PHI_D - 1).astype(np.int64)


def merl_flat_index(theta_h, theta_d, phi_d) -> np.ndarray:
    """The reader's linear index: phi_d + theta_d * 180 + theta_h * 180 * 90."""
    return (merl_phi_d_index(phi_d)
            + merl_theta_d_index(theta_d) * MERL_RES_PHI_D
            + merl_theta_h_index(theta_h) * MERL_RES_PHI_D * MERL_RES_THETA_D)


def merl_bin_centers(shape=MERL_SHAPE):
    """Per-axis sample angles of each bin: theta_h = ((i+1/2)/n)^2 pi/2, theta_d and phi_d at bin centres.

    Bin-centre points always look back up into their own bin (tested), unlike
    lower-edge points, which floating-point rounding drops one bin low.
    """
    n_th, n_td, n_pd = shape
    theta_h = ((np.arange(n_th) + 0.5) / n_th) ** 2 * HALF_PI
    theta_d = (np.arange(n_td) + 0.5) * (HALF_PI / n_td)
    phi_d = (np.arange(n_pd) + 0.5) * (np.pi / n_pd)
    return theta_h, theta_d, phi_d


def above_horizon_mask(theta_h, theta_d, phi_d) -> np.ndarray:
    """Broadcast mask of (theta_h, theta_d, phi_d) cells whose wi and wo both have z > 0.

    wi.z = cos th cos td - sin th sin td cos pd and wo.z = cos th cos td + sin th sin td cos pd
    do not depend on phi_h, so the mask holds for every fabric rotation.
    """
    th = np.asarray(theta_h, dtype=np.float64)[:, None, None]
    td = np.asarray(theta_d, dtype=np.float64)[None, :, None]
    pd = np.asarray(phi_d, dtype=np.float64)[None, None, :]
    a = np.cos(th) * np.cos(td)
    b = (np.sin(th) * np.sin(td)) * np.abs(np.cos(pd))
    return (a - b) > 0.0


def merl_cell_corner(shape=MERL_SHAPE):
    """Per-axis angles of the point of each bin where min(wi.z, wo.z) is largest: the lower
    theta_h and theta_d edges (wi.z and wo.z fall with both) and the phi_d of the bin nearest
    pi/2 (they fall with |cos phi_d|)."""
    n_th, n_td, n_pd = shape
    theta_h = (np.arange(n_th) / n_th) ** 2 * HALF_PI
    theta_d = np.arange(n_td) * (HALF_PI / n_td)
    phi_d = np.clip(HALF_PI, np.arange(n_pd) * (np.pi / n_pd), (np.arange(n_pd) + 1) * (np.pi / n_pd))
    return theta_h, theta_d, phi_d


def merl_above_horizon(shape=MERL_SHAPE) -> np.ndarray:
    """The MERL horizon rule: a cell counts as above the horizon when any part of it is, i.e.
    when its most upward point (:func:`merl_cell_corner`) has wi and wo above the surface."""
    return above_horizon_mask(*merl_cell_corner(shape))


def _lowest_z(th, td, pd):
    return np.cos(th) * np.cos(td) - np.sin(th) * np.sin(td) * np.abs(np.cos(pd))


MAX_EDGE_LEVEL = 40


def merl_level_angles(level: int, shape=MERL_SHAPE):
    """Per-axis angles of the points a fraction 2^-level of the way from each bin's most upward
    corner (:func:`merl_cell_corner`) to its centre; level 0 is the centres. Per axis, so one
    level's cells share the tabulation kernel's axis tables."""
    t = 0.5 ** level
    return tuple(e + t * (c - e) for e, c in zip(merl_cell_corner(shape), merl_bin_centers(shape)))


def merl_edge_levels(i, j, k, shape=MERL_SHAPE) -> np.ndarray:
    """Per cell, the level (:func:`merl_level_angles`) it is sampled at: 0 when its centre is
    above the horizon, else the smallest level >= 1 whose point is (a cell only partly above:
    level 1 is halfway from the corner to the centre)."""
    i, j, k = (np.asarray(a) for a in (i, j, k))
    level = np.zeros(i.shape, dtype=np.int64)
    todo = np.ones(i.shape, dtype=bool)
    for m in range(MAX_EDGE_LEVEL + 1):
        th, td, pd = merl_level_angles(m, shape)
        up = todo & (_lowest_z(th[i], td[j], pd[k]) > 0.0)
        level[up] = m
        todo &= ~up
        if not todo.any():
            break
    level[todo] = MAX_EDGE_LEVEL  # corner exactly on the horizon: as close to it as we go
    return level


def merl_sample_angles(i, j, k, shape=MERL_SHAPE):
    """Per-cell sample angles (theta_h, theta_d, phi_d) of cells (i, j, k): the centre when it
    is above the horizon, else the first point above it on the way from the cell's most upward
    corner to its centre (:func:`merl_edge_levels`), so the value stands for the part of the
    cell a renderer can see."""
    i, j, k = (np.asarray(a) for a in (i, j, k))
    level = merl_edge_levels(i, j, k, shape)
    out = [np.empty(i.shape) for _ in range(3)]
    for m in np.unique(level):
        sel = level == m
        for o, axis, idx in zip(out, merl_level_angles(int(m), shape), (i, j, k)):
            o[sel] = axis[idx[sel]]
    return tuple(out)


# --- sample angles -------------------------------------------------------------------------
#
# The seed's specular plane (its Step 1 poses): light, camera and normal in one plane, light
# and camera on opposite sides of the normal, 90 degrees apart (theta_d = 45 degrees).
SPECULAR_THETA_D_TOL_DEG = 1.0   # |theta_d - 45| of a specular-plane sample
SPECULAR_PLANE_TOL_DEG = 1.0     # how far wo may lie out of the plane of wi and the normal


def sample_angles(wi, wo) -> dict:
    """theta_h, theta_d, psi (degrees, psi folded to [0, 180)) and the specular-plane test per sample."""
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    s = wi + wo
    h = s / np.linalg.norm(s, axis=1, keepdims=True)
    r = np.hypot(h[:, 0], h[:, 1])
    theta_h = np.degrees(np.arctan2(r, h[:, 2]))
    theta_d = np.degrees(np.arctan2(np.linalg.norm(np.cross(wi, h), axis=1), np.sum(wi * h, axis=1)))
    d = wi - wo
    along_h = r > 1e-9
    phi = np.where(along_h, np.arctan2(h[:, 1], h[:, 0]), np.arctan2(d[:, 1], d[:, 0]))
    psi = np.mod(np.degrees(phi), 180.0)
    psi = np.where(psi >= 180.0 - 1e-9, 0.0, psi)
    cross = np.cross(wi, wo)
    out_of_plane = np.abs(cross[:, 2]) / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)
    opposite = wi[:, 0] * wo[:, 0] + wi[:, 1] * wo[:, 1] <= 1e-12
    in_plane = (out_of_plane <= math.sin(math.radians(SPECULAR_PLANE_TOL_DEG))) & opposite
    specular = in_plane & (np.abs(theta_d - 45.0) <= SPECULAR_THETA_D_TOL_DEG)
    return {"theta_h": theta_h, "theta_d": theta_d, "psi": psi, "specular_plane": specular}


def nearest_orientation(psi_deg) -> np.ndarray:
    """The nearest of the four measured orientations, 0, 45, 90 and 135 degrees, to each psi
    (degrees, mod 180): weft, bias, warp, bias."""
    k = np.rint(np.mod(np.asarray(psi_deg, dtype=np.float64), 180.0) / 45.0).astype(np.int64) % 4
    return 45 * k
