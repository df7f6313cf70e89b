"""Measurement plans: which fabric-frame poses to measure, and in which order to visit them.

A pose is (theta_i, phi_i, theta_o, phi_o) in DEGREES in the fabric frame,
like a capture file's rows. Built-in plans follow the seed paper (section 4):

* ``specular`` (Step 1): orientations psi = 0, 45, 90, 135 degrees; incidence
  87..3 degrees in 3 degree steps with the camera in the plane of incidence
  at 90 degrees from the light (theta_o = 90 - theta_i, theta_d = 45):
  29 poses per orientation, 116 in all. The light sits at azimuth psi.
* ``full`` (Step 2): incidence 0, 15, ..., 75 degrees from the weft, the bias
  and the warp (phi_i = 0, 45, 90); for each, the camera sweeps its arc from
  -87 to 87 degrees in 3 degree steps (both sides of the normal, so both sides
  of the mirror direction) while the stage turns the arc's plane through the
  fabric in 5 degree steps over 0..175 degrees. Poses that coincide in the
  fabric frame (the camera at the zenith, the light at the zenith) are
  measured once. ``reduced`` takes 15 degree stage steps and a 6 degree arc.
* ``specular-plus``: ``specular`` plus 84 poses (200 in all) chosen by
  D-optimal design (under the logrel loss) to identify what the specular
  plane cannot: eta, the masking form, the diffuse colour and the four-leaf
  correction. The poses ship as examples/plans/specular-plus.plan, derived
  by examples/specular_plus.py (formats/capture.md, "Built-in plans").

A plan file lists poses one per line (see formats/capture.md, "Plan files").
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from kescl.capture import protocol as P
from kescl.errors import KesclError


class Pose(NamedTuple):
    """One measurement geometry in the fabric frame, degrees."""

    theta_i: float
    phi_i: float
    theta_o: float
    phi_o: float


@dataclass(frozen=True)
class Plan:
    """A named list of poses; ``sha256`` identifies it in journals and capture headers."""

    name: str
    poses: np.ndarray          # (N, 4) degrees, canonical (see canonical_poses)

    @property
    def n(self) -> int:
        return int(self.poses.shape[0])

    @property
    def sha256(self) -> str:
        text = "".join("%.6f %.6f %.6f %.6f\n" % tuple(p) for p in self.poses.tolist())
        return hashlib.sha256(text.encode("ascii")).hexdigest()


def canonical_poses(poses) -> np.ndarray:
    """(N, 4) float64 with phi in [0, 360) and phi = 0 where theta = 0 (the azimuth means nothing there)."""
    a = np.array(poses, dtype=np.float64).reshape(-1, 4)
    a[:, 1] = np.mod(a[:, 1], 360.0)
    a[:, 3] = np.mod(a[:, 3], 360.0)
    a[a[:, 0] == 0.0, 1] = 0.0
    a[a[:, 2] == 0.0, 3] = 0.0
    return a + 0.0                                     # no negative zeros


def specular_plan() -> list[Pose]:
    """The seed's Step 1: 4 orientations x 29 incidences in the specular plane, theta_d = 45 degrees."""
    poses = [(ti, psi, 90.0 - ti, psi + 180.0)
             for psi in (0.0, 45.0, 90.0, 135.0) for ti in np.arange(87.0, 2.0, -3.0)]
    return [Pose(*p) for p in canonical_poses(poses).tolist()]


def full_plan(reduced: bool = False) -> list[Pose]:
    """The seed's Step 2 (33,424 poses), or a reduced version of it (5,392 poses)."""
    stage_step, arc_step = (15.0, 6.0) if reduced else (5.0, 3.0)
    arc_max = 84.0 if reduced else 87.0
    arc = np.arange(-arc_max, arc_max + 0.5 * arc_step, arc_step)
    poses = []
    for ti in np.arange(0.0, 76.0, 15.0):
        for pi_ in ((0.0,) if ti == 0.0 else (0.0, 45.0, 90.0)):
            poses.append((ti, pi_, 0.0, 0.0))
            for plane in np.arange(0.0, 180.0, stage_step):
                for c in arc[arc != 0.0]:
                    poses.append((ti, pi_, abs(c), plane if c > 0 else plane + 180.0))
    return [Pose(*p) for p in canonical_poses(poses).tolist()]


def read_plan_file(path) -> np.ndarray:
    """Poses from a plan file; KesclError naming the line for anything that is not a valid pose."""
    from kescl.text import read_text

    path = Path(path)
    if not path.exists():
        raise KesclError(f"plan file {path} does not exist; use --plan specular, --plan specular-plus, "
                         f"--plan full or a file of poses.")
    return parse_plan(read_text(path, "a plan file"), path)


def parse_plan(text: str, path) -> np.ndarray:
    """Poses from a plan file's text (``path`` names it in messages)."""
    from kescl.text import parse_number

    lines = text.splitlines()
    poses, where = [], []
    for number, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].replace(",", " ").strip()
        if not text:
            continue
        cells = text.split()
        if len(cells) != 4:
            raise KesclError(f"{path} line {number}: expected 4 angles (theta_i phi_i theta_o phi_o), "
                             f"got {len(cells)}.")
        try:
            pose = [parse_number(c) for c in cells]
        except ValueError:
            raise KesclError(f"{path} line {number}: '{text}' holds something that is not a number.") from None
        if not np.all(np.isfinite(pose)):
            raise KesclError(f"{path} line {number}: angles must be finite numbers.")
        if not (0.0 <= pose[0] <= 90.0 and 0.0 <= pose[2] <= 90.0):
            raise KesclError(f"{path} line {number}: theta_i and theta_o must lie in [0, 90] degrees.")
        poses.append(pose)
        where.append(number)
    if not poses:
        raise KesclError(f"plan file {path} lists no poses.")
    canon = canonical_poses(poses)
    _, first, inverse = np.unique(np.round(canon, 6), axis=0, return_index=True, return_inverse=True)
    repeats = np.flatnonzero(first[inverse.ravel()] != np.arange(len(canon)))
    if repeats.size:
        k = int(repeats[0])
        raise KesclError(f"{path} line {where[k]}: repeats the pose of line {where[first[inverse.ravel()[k]]]}; "
                         f"each pose is measured once.")
    # The axes move in steps of 0.001 degrees (protocol.fmt_angle): poses that land on the same
    # axis positions would be measured as one pose twice.
    axes = np.column_stack(P.fabric_to_axes(*canon.T))
    steps = np.array([[float(P.fmt_angle(a)) for a in row] for row in axes.tolist()]) + 0.0  # -0.000 is 0
    _, first, inverse = np.unique(steps, axis=0, return_index=True, return_inverse=True)
    repeats = np.flatnonzero(first[inverse.ravel()] != np.arange(len(canon)))
    if repeats.size:
        k = int(repeats[0])
        raise KesclError(f"{path} line {where[k]}: the pose is closer to the pose of line "
                         f"{where[first[inverse.ravel()[k]]]} than the axes' 0.001 degree resolution, so "
                         f"the OGM would measure one pose twice; drop one of them or move it further.")
    return canon


SPECULAR_PLUS_FILE = "specular-plus.plan"


def specular_plus_plan() -> np.ndarray:
    """The seed's Step 1 and the 84 D-optimal poses of examples/plans/specular-plus.plan (canonical)."""
    from kescl.fileio import resource_dir

    text = resource_dir("kescl.examples.plans", "examples/plans").joinpath(SPECULAR_PLUS_FILE).read_text()
    return parse_plan(text, f"examples/plans/{SPECULAR_PLUS_FILE}")


def load_plan(spec: str, reduced: bool = False) -> Plan:
    """``specular``, ``specular-plus``, ``full`` (optionally reduced) or a plan file path."""
    if reduced and spec != "full":
        raise KesclError("--reduced applies to --plan full only.")
    if spec == "specular":
        return Plan("specular", canonical_poses(specular_plan()))
    if spec == "specular-plus":
        return Plan("specular-plus", specular_plus_plan())
    if spec == "full":
        return Plan("full-reduced" if reduced else "full", canonical_poses(full_plan(reduced)))
    return Plan(Path(spec).name, read_plan_file(spec))


# --- visiting order ---------------------------------------------------------------------

def _serpentine(ranks: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Boustrophedon order over integer grid coordinates (outer axis first).

    Each level's coordinate is reversed when the group it sits in has odd
    position in the traversal (a reflected mixed-radix Gray order), so
    consecutive poses differ mostly in the innermost axis.
    """
    parity = np.zeros(len(ranks), dtype=np.int64)
    keys = []
    for level, size in enumerate(sizes):
        d = ranks[:, level]
        d = np.where(parity == 1, size - 1 - d, d)
        keys.append(d)
        parity = (parity * (size % 2) + d) % 2
    return np.lexsort(keys[::-1])


def order_poses(axes: np.ndarray, speeds, settle: float, start=None) -> tuple[np.ndarray, float]:
    """An order of axis positions (N, 4) with short travel, and its total travel time in seconds.

    Tries every nesting of the four axes as a serpentine sweep (and its
    reverse from the start position) and keeps the quickest.
    """
    n = len(axes)
    if n == 0:
        return np.zeros(0, dtype=np.int64), 0.0
    start = np.zeros(4) if start is None else np.asarray(start, dtype=np.float64)
    ranks, sizes = [], []
    for j in range(4):
        values, inverse = np.unique(np.round(axes[:, j], 3), return_inverse=True)
        ranks.append(inverse.ravel())
        sizes.append(len(values))
    ranks = np.column_stack(ranks)
    best = None
    for nesting in itertools.permutations(range(4)):
        order = _serpentine(ranks[:, nesting], [sizes[j] for j in nesting])
        for candidate in (order, order[::-1]):
            path = np.vstack([start, axes[candidate]])
            cost = float(P.travel_time(path[:-1], path[1:], speeds, settle).sum())
            if best is None or cost < best[1]:
                best = (candidate, cost)
    return best
