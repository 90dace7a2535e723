"""Kinematics from module data alone: joint placements of a composition without a pinocchio model.

The exact necessary conditions of the elimination (reach, wrist centre, rank) need only where each motor
axis sits relative to the previous one and where the TCP sits in the last joint frame. This module
computes them from the module library the way :func:`celltool.robot.model.chain_from_modules` does, but
incrementally by module prefix: the design space is a tree of prefixes (every composition of a subtree
shares its first modules), so a block of consecutive compositions reuses the prefix states already built
(:class:`ChainGeometry`, an LRU memo keyed by the prefix's module ids).

Frames (as in :mod:`celltool.robot.model`): ``placements[k]`` is the frame of motor joint ``k + 1`` in the
frame of joint ``k`` after its rotation (``placements[0]`` in the world frame: the base is bolted to the
origin); ``tcp`` is the TCP in the last joint frame. At ``q``, the world frame of joint ``k`` after its
rotation is ``T_k = T_{k-1} @ placements[k - 1] @ Rz(q_k)``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from celltool.robot.modules import ROT_X_PI, Module, ModuleLibrary

PREFIX_MEMO = 200_000  #: prefix states kept (each a handful of 4x4 arrays)


@dataclass(frozen=True)
class Kinematics:
    """Where the motors of one composition sit (module data only).

    Attributes:
        placements: (n, 4, 4) joint ``k + 1`` in the frame of joint ``k`` (the first in the world frame).
        tcp: (4, 4) the TCP in the frame of the last joint (in the world frame when ``n == 0``).
    """

    placements: np.ndarray
    tcp: np.ndarray

    @property
    def n(self) -> int:
        return int(self.placements.shape[0])


@dataclass(frozen=True)
class _Prefix:
    placements: np.ndarray  # (n, 4, 4), read-only: shared with the prefixes that add no motor
    T: np.ndarray  # the open body's frame in the current joint frame
    last: Module | None


_NO_PLACEMENTS = np.zeros((0, 4, 4))
_NO_PLACEMENTS.flags.writeable = False


class ChainGeometry:
    """Builds :class:`Kinematics` of compositions, memoizing prefix states.

    Args:
        library: the module library the compositions come from.
    """

    def __init__(self, library: ModuleLibrary) -> None:
        self.library = library
        self._memo: OrderedDict[tuple[str, ...], _Prefix] = OrderedDict()
        #: per module id: the inverse of its input connector's pose, computed once (the same array, so
        #: the same numbers, as computed each time)
        self._inp_inv: dict[str, np.ndarray] = {}
        self.prefix_hits = 0
        self.prefix_misses = 0

    def _inverse_input(self, m: Module) -> np.ndarray:
        inv = self._inp_inv.get(m.id)
        if inv is None:
            inv = self._inp_inv[m.id] = np.linalg.inv(m.inp.pose)
        return inv

    def _prefix(self, ids: tuple[str, ...]) -> _Prefix:
        hit = self._memo.get(ids)
        if hit is not None:
            self._memo.move_to_end(ids)
            self.prefix_hits += 1
            return hit
        self.prefix_misses += 1
        m = self.library[ids[-1]]
        if len(ids) == 1:
            T = ROT_X_PI @ self._inverse_input(m)
            before = _NO_PLACEMENTS
        else:
            prev = self._prefix(ids[:-1])
            assert prev.last is not None
            # the same products in the same order as chain_from_modules (bit for bit)
            T = prev.T @ prev.last.out.pose @ ROT_X_PI @ self._inverse_input(m)
            before = prev.placements
        added: list[np.ndarray] = []
        for j in m.joints:
            if j.type == "fixed":
                T = T @ j.pose_parent @ j.pose_child
            else:
                added.append(T @ j.pose_parent)
                T = np.array(j.pose_child, dtype=float)
        placements = before
        if added:  # a new motor: a new array (the values copied exactly), read-only like the others
            placements = np.concatenate([before, np.stack(added)])
            placements.flags.writeable = False
        state = _Prefix(placements, T, m)
        self._memo[ids] = state
        if len(self._memo) > PREFIX_MEMO:
            self._memo.popitem(last=False)
        return state

    def kinematics(self, ids: Sequence[str]) -> Kinematics:
        """The :class:`Kinematics` of the composition with module ids ``ids`` (base first, tool last)."""
        state = self._prefix(tuple(ids))
        assert state.last is not None
        tcp = state.T @ state.last.out.pose
        return Kinematics(state.placements, tcp)


def forward(kin: Kinematics, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint origins, joint axes and the TCP pose at configurations ``Q``.

    Args:
        kin: the composition's kinematics.
        Q: (B, n) joint angles [rad].

    Returns:
        origins (B, n, 3), axes (B, n, 3) in the world frame, and TCP poses (B, 4, 4).
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, kin.n)
    B = Q.shape[0]
    T = np.broadcast_to(np.eye(4), (B, 4, 4)).copy()
    origins = np.empty((B, kin.n, 3))
    axes = np.empty((B, kin.n, 3))
    c, s = np.cos(Q), np.sin(Q)
    for k in range(kin.n):  # a loop over the joints (<= max motors), batched over configurations
        T = T @ kin.placements[k]
        origins[:, k] = T[:, :3, 3]
        axes[:, k] = T[:, :3, 2]
        Rz = np.zeros((B, 4, 4))
        Rz[:, 0, 0] = c[:, k]
        Rz[:, 0, 1] = -s[:, k]
        Rz[:, 1, 0] = s[:, k]
        Rz[:, 1, 1] = c[:, k]
        Rz[:, 2, 2] = 1.0
        Rz[:, 3, 3] = 1.0
        T = T @ Rz
    return origins, axes, T @ kin.tcp


def jacobian_rank(kin: Kinematics, Q: np.ndarray, tol: float = 1e-6) -> int:
    """The largest rank of the 6D TCP Jacobian over the configurations ``Q`` (B, n).

    The rank is generic: it takes its largest value at almost every configuration, so a few random
    configurations find it.
    """
    if kin.n == 0:
        return 0
    origins, axes, tip = forward(kin, Q)
    lever = tip[:, None, :3, 3] - origins  # (B, n, 3)
    J = np.concatenate([np.cross(axes, lever), axes], axis=2)  # (B, n, 6): the columns of J
    s = np.linalg.svd(J, compute_uv=False)  # (B, min(n, 6))
    return int(np.max(np.sum(s > tol, axis=1)))
