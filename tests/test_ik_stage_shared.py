"""The elimination's screening (stages 1-6 and their IK sets) is shared by planners with the same IK settings."""

from __future__ import annotations

import numpy as np
import pytest

from celltool.elimination.chain import ScreenJob, screen_block
from celltool.elimination.criteria import DEFAULT_CHAIN
from celltool.motion.ik import InverseKinematics
from celltool.robot import DEFAULT_COMPOSITION, DesignSpace


@pytest.fixture()
def solves(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the IK batches solved (every IK solve, of the criteria or of a plan context, runs one)."""
    count = [0]
    original = InverseKinematics._iterate

    def counting(self, Q0, Rd, pd):  # type: ignore[no-untyped-def]
        count[0] += 1
        return original(self, Q0, Rd, pd)

    monkeypatch.setattr(InverseKinematics, "_iterate", counting)
    return count


def _job(tmp_path, planner: str, options: dict) -> ScreenJob:
    from celltool.scenarios import resolve_scene

    centre = DesignSpace(min_motors=4).rank(DEFAULT_COMPOSITION)
    scene = resolve_scene("palletization:simple", seed=0, boxes=1)
    return ScreenJob(
        block=0,
        ranks=(centre - 28, centre + 12),
        explicit=False,
        space={"library": None, "max_modules": 10, "max_motors": 6, "min_motors": 4},
        scene=scene.to_dict(),
        chain=tuple((name, {}) for name in DEFAULT_CHAIN),
        planner=planner,
        planner_options=options,
        seed=0,
        cache={"directory": str(tmp_path / "cache"), "enabled": True, "refresh": False},
    )


def test_a_second_planner_reads_the_screening_from_the_cache(tmp_path, solves):
    first = screen_block(_job(tmp_path, "spline", {}))
    n_first = solves[0]
    assert n_first >= 20 and first.survivors.size >= 5
    second = screen_block(_job(tmp_path, "astar", {}))
    assert solves[0] == n_first  # nothing solved again
    # the same verdicts, seeds and bounds
    assert list(second.stage) == list(first.stage) and second.reason == first.reason
    np.testing.assert_array_equal(second.seed, first.seed)
    np.testing.assert_array_equal(second.lower_bound, first.lower_bound)
    ik = DEFAULT_CHAIN.index("ik")
    # other IK settings are other IK sets: the screening is computed anew
    third = screen_block(_job(tmp_path, "astar", {"ik": {"n_seeds": 40}}))
    assert solves[0] > n_first + 10
    assert np.count_nonzero(third.stage >= ik) == np.count_nonzero(first.stage >= ik)
