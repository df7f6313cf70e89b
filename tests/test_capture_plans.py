"""Measurement plans: the seed's counts and geometry, plan files, travel-aware ordering."""

from __future__ import annotations

import numpy as np
import pytest

from kescl.capture import protocol as P
from kescl.capture.device import VirtualOGM
from kescl.capture.plans import canonical_poses, full_plan, load_plan, order_poses, specular_plan
from kescl.errors import KesclError
from kescl.geometry import angles_to_half_diff

SPEEDS = [VirtualOGM.SPEEDS[a] for a in P.AXES]


def test_specular_plan_is_the_seeds_step_1():
    poses = canonical_poses(specular_plan())
    assert len(poses) == 116
    theta_h, _, theta_d, _ = angles_to_half_diff(*np.radians(poses).T)
    np.testing.assert_allclose(np.degrees(theta_d), 45.0, atol=1e-9)       # angle(wi, wo) = 90
    np.testing.assert_allclose(np.degrees(theta_h), np.abs(poses[:, 0] - 45.0), atol=1e-9)
    for psi in (0.0, 45.0, 90.0, 135.0):
        rows = poses[poses[:, 1] == psi]
        assert len(rows) == 29 and rows[:, 0].tolist() == list(range(87, 2, -3))
        np.testing.assert_allclose(rows[:, 3], psi + 180.0)                  # camera opposite the light


def test_full_plan_counts_and_coverage():
    full = canonical_poses(full_plan())
    assert len(full) == 33424 == 16 * (36 * 58 + 1)
    assert len(np.unique(full, axis=0)) == len(full)
    assert sorted(set(full[:, 0])) == [0, 15, 30, 45, 60, 75]
    assert set(full[full[:, 0] > 0, 1]) == {0.0, 45.0, 90.0}
    assert full[:, 2].max() == 87.0 and set(np.diff(np.unique(full[:, 2]))) == {3.0}
    reduced = canonical_poses(full_plan(reduced=True))
    assert len(reduced) == 5392 == 16 * (12 * 28 + 1)


def test_plan_file_is_parsed_and_refused_with_line_numbers(tmp_path):
    good = tmp_path / "ok.plan"
    good.write_text("# my plan\n45 0 45 180\n\n30, 90, 60, 270  # a comment\n0 33 10 0\n")
    plan = load_plan(str(good))
    assert plan.name == "ok.plan" and plan.n == 3
    assert plan.poses.tolist()[2] == [0.0, 0.0, 10.0, 0.0]             # no azimuth at the zenith
    for text, match in [("45 0 45\n", "line 1: expected 4 angles"),
                        ("45 0 45 180\n45 0 x 180\n", "line 2: .* not a number"),
                        ("95 0 45 180\n", "line 1: theta_i and theta_o must lie in"),
                        ("1 2 3 4\n45 0 45 180\n45 360 45 -180\n", "line 3: repeats the pose of line 2"),
                        ("# nothing\n", "lists no poses")]:
        bad = tmp_path / "bad.plan"
        bad.write_text(text)
        with pytest.raises(KesclError, match=match):
            load_plan(str(bad))
    with pytest.raises(KesclError, match="does not exist"):
        load_plan(str(tmp_path / "missing.plan"))
    with pytest.raises(KesclError, match="--reduced applies to --plan full only"):
        load_plan("specular", reduced=True)


def test_order_is_a_permutation_and_cuts_travel():
    poses = canonical_poses(full_plan(reduced=True))
    axes = np.column_stack(P.fabric_to_axes(*poses.T))
    rng = np.random.default_rng(0)
    shuffled = axes[rng.permutation(len(axes))]
    order, cost = order_poses(shuffled, SPEEDS, 0.25)
    assert sorted(order.tolist()) == list(range(len(axes)))
    path = np.vstack([np.zeros(4), shuffled[order]])
    assert cost == pytest.approx(P.travel_time(path[:-1], path[1:], SPEEDS, 0.25).sum())
    given = np.vstack([np.zeros(4), shuffled])
    assert cost < 0.4 * P.travel_time(given[:-1], given[1:], SPEEDS, 0.25).sum()
    # Close to the floor: every pose costs at least one settle plus the smallest camera step.
    assert cost < 1.15 * len(axes) * (0.25 + 6.0 / VirtualOGM.SPEEDS["CZ"])


def test_specular_plus_is_the_specular_plan_and_84_poses_off_the_plane():
    from kescl.fit.seed import sample_angles
    from kescl.geometry import angles_to_dirs

    plus, spec = load_plan("specular-plus"), load_plan("specular")
    assert plus.n == 200 and plus.name == "specular-plus"
    np.testing.assert_array_equal(plus.poses[:116], spec.poses)
    extra = plus.poses[116:]
    ang = sample_angles(*angles_to_dirs(*np.radians(extra).T))
    at_orientation = np.abs(((ang["psi"] + 22.5) % 45.0) - 22.5) <= 3.0
    assert not np.any(ang["specular_plane"] & at_orientation)   # seed mode reads none as a curve sample
    assert np.ptp(ang["theta_d"]) > 30.0                        # theta_d spread: eta and masking show


def test_specular_plus_file_is_what_its_derivation_gives():
    """examples/specular_plus.py regenerates the shipped plan exactly (greedy D-optimal, deterministic)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "examples" / "specular_plus.py"
    run = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "matches" in run.stdout and "masking mix" in run.stdout
