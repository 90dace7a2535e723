"""The compiled IK kernel against the numpy reference path, on many random serial chains."""

from __future__ import annotations

import numpy as np
import pytest

from celltool.errors import UsageError
from celltool.motion.ik import IKOptions, IKRobot, InverseKinematics, default_backend
from celltool.motion.ways import wrap

pin = pytest.importorskip("pinocchio")


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return pin.Quaternion(*(q / np.linalg.norm(q))).toRotationMatrix()


def _random_chain(rng: np.random.Generator, nq: int, limited: bool) -> IKRobot:
    """A serial chain of nq revolute joints about z, random joint placements and TCP (a generic arm)."""
    model = pin.Model()
    for k in range(nq):
        model.addJoint(k, pin.JointModelRZ(), pin.SE3(_rotation(rng), rng.uniform(-0.3, 0.3, 3)), f"j{k}")
    tcp = model.addFrame(
        pin.Frame("tcp", nq, 0, pin.SE3(_rotation(rng), rng.uniform(-0.2, 0.2, 3)), pin.FrameType.OP_FRAME)
    )
    lo = np.full(nq, -np.inf)
    hi = np.full(nq, np.inf)
    if limited:  # the first two joints limited to +-2.5 rad: some solutions are dropped
        lo[:2], hi[:2] = -2.5, 2.5
    return IKRobot(model, int(tcp), lo, hi)


def _cases(n: int = 24) -> list[tuple[IKRobot, np.ndarray]]:
    """n random chains (5 and 6 joints, some with limits), each with one reachable pose."""
    rng = np.random.default_rng(2026)
    out = []
    for t in range(n):
        nq = 6 if t % 3 else 5
        robot = _random_chain(rng, nq, limited=t % 4 == 0)
        ik = InverseKinematics(robot, backend="numpy")
        out.append((robot, ik.chain.tip_pose(rng.uniform(-np.pi, np.pi, (1, nq)))[0]))
    return out


def _same_set(A: np.ndarray, B: np.ndarray, tol: float) -> bool:
    if A.shape != B.shape:
        return False
    if A.shape[0] == 0:
        return True
    d = np.abs(wrap(A[:, None, :] - B[None, :, :])).max(axis=2)
    return bool(np.all(d.min(axis=1) < tol) and np.all(d.min(axis=0) < tol))


def test_error_kernel_matches_the_numpy_error() -> None:
    rng = np.random.default_rng(7)
    for robot, T in _cases(6):
        ik = InverseKinematics(robot, backend="compiled")
        Q = rng.uniform(-np.pi, np.pi, (50, robot.nq))
        Rd = np.ascontiguousarray(np.repeat(T[None, :3, :3], 50, axis=0))
        pd = np.ascontiguousarray(np.repeat(T[None, :3, 3], 50, axis=0))
        np.testing.assert_allclose(ik._verify(Q, Rd, pd), ik._error(Q, Rd, pd, jacobian=False)[0], atol=1e-12)


def test_rows_iterate_to_the_same_configurations() -> None:
    """From the same initial configurations, the rows of both backends end where the other ends."""
    rng = np.random.default_rng(11)
    agree = total = 0
    for robot, T in _cases(12):
        c = InverseKinematics(robot, backend="compiled")
        n = InverseKinematics(robot, backend="numpy")
        Q0 = rng.uniform(-np.pi, np.pi, (48, robot.nq))
        Rd = np.ascontiguousarray(np.repeat(T[None, :3, :3], 48, axis=0))
        pd = np.ascontiguousarray(np.repeat(T[None, :3, 3], 48, axis=0))
        Qc, it_c, rows_c = c._iterate(Q0, Rd, pd)
        Qn, it_n, rows_n = n._iterate(Q0, Rd, pd)
        ok = np.linalg.norm(n._error(Qn, Rd, pd, jacobian=False)[0], axis=1) < 1e-4
        same = np.abs(wrap(Qc - Qn)).max(axis=1) < 1e-9
        agree += int(np.count_nonzero(same & ok))
        total += int(np.count_nonzero(ok))
        # the same work, up to the few rows whose paths part
        assert abs(rows_c - rows_n) <= 0.1 * rows_n
    assert total > 200
    assert agree >= total - 1  # measured: every converged row, within 4e-13 rad


def test_same_solutions_as_the_numpy_path_on_random_chains() -> None:
    opts = IKOptions(n_seeds=48)
    matched = 0
    cases = _cases()
    for t, (robot, T) in enumerate(cases):
        frames = [T, T @ np.diag([-1.0, -1.0, 1.0, 1.0])]  # two alternative frames, as the box poses have
        a = InverseKinematics(robot, opts, backend="compiled").solve_detailed(
            frames, np.random.default_rng(t)
        )
        b = InverseKinematics(robot, opts, backend="numpy").solve_detailed(frames, np.random.default_rng(t))
        assert a.solutions.shape[0] >= 1 and b.solutions.shape[0] >= 1  # the pose is reachable
        assert np.all(a.residuals < 1e-4) and np.all((a.solutions >= -np.pi) & (a.solutions < np.pi))
        assert abs(a.converged_seeds - b.converged_seeds) <= 0.1 * a.seeds
        matched += _same_set(a.solutions, b.solutions, 1e-6)
    assert matched == len(cases)


def test_the_backend_is_chosen_by_celltool_ik(monkeypatch: pytest.MonkeyPatch) -> None:
    robot, _ = _cases(1)[0]
    monkeypatch.setenv("CELLTOOL_IK", "numpy")
    assert default_backend() == "numpy" and InverseKinematics(robot).backend == "numpy"
    monkeypatch.setenv("CELLTOOL_IK", "fortran")
    with pytest.raises(UsageError, match="CELLTOOL_IK"):
        InverseKinematics(robot)
    monkeypatch.delenv("CELLTOOL_IK")
    assert InverseKinematics(robot).backend == "compiled"
    with pytest.raises(ValueError, match="unknown IK backend"):
        InverseKinematics(robot, backend="fortran")
    a = InverseKinematics(robot, backend="numpy").cache_description(np.eye(4), 0)
    b = InverseKinematics(robot, backend="compiled").cache_description(np.eye(4), 0)
    assert a != b and {k: v for k, v in a.items() if k != "backend"} == {
        k: v for k, v in b.items() if k != "backend"
    }


@pytest.mark.parametrize("n_seeds", [1, 3, 7])
def test_fewer_seeds_than_lanes_solve_as_the_numpy_path(n_seeds: int) -> None:
    """A batch smaller than the kernel's lanes leaves lanes unused (angle 0): they must not divide by zero."""
    opts = IKOptions(n_seeds=n_seeds)
    for t, (robot, T) in enumerate(_cases(4)):
        a = InverseKinematics(robot, opts, backend="compiled").solve_detailed([T], np.random.default_rng(t))
        b = InverseKinematics(robot, opts, backend="numpy").solve_detailed([T], np.random.default_rng(t))
        assert a.seeds == b.seeds == n_seeds
        assert abs(a.converged_seeds - b.converged_seeds) <= 1
        if a.solutions.shape[0] and b.solutions.shape[0]:
            assert np.all(a.residuals < 1e-4)


def test_the_compiled_wrap_is_numpys_to_the_bit() -> None:
    from celltool.motion.ik_compiled import _wrap

    tiny = np.nextafter(0.0, 1.0)
    x = np.concatenate(
        [
            [
                0.0,
                -0.0,
                np.pi,
                -np.pi,
                np.nextafter(np.pi, 0.0),
                np.nextafter(-np.pi, 0.0),
                -tiny,
                tiny,
                -1e-17,
            ],
            [3 * np.pi, -3 * np.pi, 2 * np.pi, -2 * np.pi, 1e5, -1e5],
            np.random.default_rng(3).uniform(-10.0, 10.0, 2000),
        ]
    )
    got = np.array([_wrap(v) for v in x])
    np.testing.assert_array_equal(got, wrap(x))


@pytest.mark.parametrize("kept_first", [True, False])
def test_the_compiled_deduplication_keeps_what_numpy_keeps(kept_first: bool) -> None:
    """Near-duplicates within and across the wrap at +-pi, at distances close to the tolerance."""
    from celltool.motion.ik_compiled import dedupe

    rng = np.random.default_rng(5)
    tol = 1e-3
    for _ in range(30):
        base = rng.uniform(-np.pi, np.pi, (6, 5))
        base[:, 0] = np.where(rng.random(6) < 0.5, np.pi - 2e-4, base[:, 0])  # next to the wrap
        Q = wrap(base[rng.integers(0, 6, 40)] + rng.choice([0.0, 0.4e-3, 0.9e-3, 1.0e-3, 1.1e-3], (40, 5)))
        if (
            kept_first
        ):  # the solver's rule: a kept row k takes the later rows j with |wrap(Q[k] - Q[j])| < tol
            ref = InverseKinematics(_cases(1)[0][0], backend="numpy")._dedupe(Q)
        else:  # dedupe_wrapped's rule: row i goes when |wrap(Q[i] - Q[k])| < tol for an earlier kept k
            diff = np.abs(wrap(Q[:, None, :] - Q[None, :, :])).max(axis=2)
            ref = np.ones(len(Q), dtype=bool)
            for i in range(1, len(Q)):
                ref[i] = not np.any(diff[i, :i][ref[:i]] < tol)
        got = dedupe(Q, tol, kept_first=kept_first)
        np.testing.assert_array_equal(got, ref)
        assert 1 <= got.sum() < len(Q)
    assert dedupe(np.zeros((0, 5)), tol, kept_first=kept_first).shape == (0,)
