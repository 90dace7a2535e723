"""Batched forward kinematics and Jacobians of serial revolute chains, in numpy.

The hot paths of celltool (IK restarts, the collision checker, VP-STO populations) need the kinematics
of thousands of configurations at once. A :class:`SerialChain` is built once from a pinocchio model and
evaluates a whole batch ``Q`` of shape (B, nq) with a handful of vectorized numpy operations per joint,
instead of one pinocchio call per configuration.

Supported models: a serial chain of single-coordinate revolute joints (joint i's parent is joint i-1;
types RX, RY, RZ and RevoluteUnaligned), which is what celltool builds from module compositions and what
``load_urdf_robot`` produces. Joint frames follow pinocchio: the world placement of joint i is
``T_i = T_{i-1} * jointPlacement_i * Rot(axis_i, q_i)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _joint_axis(joint: Any) -> np.ndarray:
    name = joint.shortname()
    if name in _AXES:
        return np.array(_AXES[name])
    if name == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float).reshape(3)
        return axis / np.linalg.norm(axis)
    raise ValueError(f"joint type {name} is not a single-coordinate revolute joint")


class SerialChain:
    """Vectorized kinematics of a serial revolute chain built from a pinocchio model.

    Args:
        model: pinocchio Model of a serial chain of 1-coordinate revolute joints (nq == nv).
        tip_frame_id: index of the frame whose pose :meth:`tip` returns (the TCP), or None for the
            last joint's frame.

    Attributes:
        nq: number of joints.
        axes: (nq, 3) joint axes in their joint frames.
    """

    def __init__(self, model: Any, tip_frame_id: int | None = None) -> None:
        nj = model.njoints - 1
        if model.nq != nj or model.nv != nj:
            raise ValueError(
                f"expected nq == nv == number of joints, got nq={model.nq} nv={model.nv} joints={nj}"
            )
        for i in range(1, model.njoints):
            if model.parents[i] != i - 1:
                raise ValueError("the model is not a serial chain (joint parents must be 0, 1, 2, ...)")
            if model.joints[i].idx_q != i - 1:
                raise ValueError("joint coordinates are not in chain order")
        axes = np.array([_joint_axis(model.joints[i]) for i in range(1, model.njoints)]).reshape(nj, 3)
        placements = [model.jointPlacements[i + 1] for i in range(nj)]
        rotations = np.array([np.array(pl.rotation) for pl in placements]).reshape(nj, 3, 3)
        translations = np.array([np.array(pl.translation) for pl in placements]).reshape(nj, 3)
        if tip_frame_id is None:
            self._tables(axes, rotations, translations, nj, np.eye(3), np.zeros(3))
        else:
            frame = model.frames[int(tip_frame_id)]
            self._tables(
                axes,
                rotations,
                translations,
                int(frame.parentJoint),
                np.array(frame.placement.rotation),
                np.array(frame.placement.translation),
            )

    @classmethod
    def from_placements(cls, placements: np.ndarray, tip: np.ndarray) -> SerialChain:
        """The chain of joints about their z axes from its placements, without a pinocchio model.

        Args:
            placements: (nq, 4, 4) joint ``i + 1`` in the frame of joint ``i`` (the first in the world).
            tip: (4, 4) the tip frame in the last joint's frame.

        The tables are those of a pinocchio model with ``JointModelRZ`` joints at ``SE3(placements[i])``
        and the tip frame ``SE3(tip)`` on the last joint (the same numbers, to the bit).
        """
        P = np.asarray(placements, dtype=float).reshape(-1, 4, 4)
        T = np.asarray(tip, dtype=float).reshape(4, 4)
        nq = P.shape[0]
        chain = cls.__new__(cls)
        axes = np.tile(np.array(_AXES["JointModelRZ"]), (nq, 1))
        chain._tables(axes, P[:, :3, :3].copy(), P[:, :3, 3].copy(), nq, T[:3, :3].copy(), T[:3, 3].copy())
        return chain

    def _tables(
        self,
        axes: np.ndarray,
        rotations: np.ndarray,
        translations: np.ndarray,
        tip_joint: int,
        tip_R: np.ndarray,
        tip_p: np.ndarray,
    ) -> None:
        """The constant parts of A_i(q) = Rp_i Rot(axis_i, q) = Rp_i + sin(q) Rp_i K_i + (1 - cos(q)) Rp_i K_i^2."""
        nj = axes.shape[0]
        self.nq = nj
        self.axes = axes
        self._Rp = np.empty((nj, 3, 3))
        self._pp = np.empty((nj, 3))
        self._M1 = np.empty((nj, 3, 3))
        self._M2 = np.empty((nj, 3, 3))
        for i in range(nj):
            Rp = rotations[i]
            K = _skew(self.axes[i])
            self._Rp[i] = Rp
            self._pp[i] = translations[i]
            self._M1[i] = Rp @ K
            self._M2[i] = Rp @ K @ K
        self.tip_joint = int(tip_joint)
        self._tip_R = tip_R
        self._tip_p = tip_p

    def _as_batch(self, Q: Any) -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if Q.ndim == 1:
            Q = Q[None, :]
        if Q.ndim != 2 or Q.shape[1] != self.nq:
            raise ValueError(f"expected configurations of shape (B, {self.nq}), got {Q.shape}")
        return Q

    def frames_soa(self, Q: Any) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """World placements of the base and every joint in structure-of-arrays layout (the fast path).

        Args:
            Q: (B, nq) joint angles [rad] (or (nq,)).

        Returns:
            R: list of nq + 1 arrays (3, 3, B), index 0 the base (identity), index i joint i.
            p: list of nq + 1 arrays (3, B) [m].
        """
        Q = self._as_batch(Q)
        B = Q.shape[0]
        s = np.sin(Q).T  # (nq, B)
        c1 = 1.0 - np.cos(Q).T
        R = [np.broadcast_to(np.eye(3)[:, :, None], (3, 3, B))]
        p = [np.zeros((3, B))]
        for i in range(self.nq):
            A = self._Rp[i][:, :, None] + self._M1[i][:, :, None] * s[i] + self._M2[i][:, :, None] * c1[i]
            Rprev = R[i]
            p.append(p[i] + (Rprev * self._pp[i][None, :, None]).sum(1))
            R.append((Rprev[:, :, None, :] * A[None, :, :, :]).sum(1))
        return R, p

    def joint_frames(self, Q: Any) -> tuple[np.ndarray, np.ndarray]:
        """World placements of the base and of every joint frame.

        Args:
            Q: (B, nq) joint angles [rad] (or (nq,)).

        Returns:
            R: (B, nq + 1, 3, 3) rotations, index 0 the base (identity), index i joint i.
            p: (B, nq + 1, 3) positions [m].
        """
        R, p = self.frames_soa(Q)
        return np.stack(R).transpose(3, 0, 1, 2), np.stack(p).transpose(2, 0, 1)

    def points_soa(self, Q: Any, joint: Any, local: Any) -> np.ndarray:
        """World positions of points fixed in joint frames, as a (3, m, B) array (the fast path).

        Args:
            Q: (B, nq) joint angles [rad].
            joint: (m,) joint index of each point (0 = fixed to the base).
            local: (m, 3) point coordinates in their joint frame [m].
        """
        R, p = self.frames_soa(Q)
        joint = np.asarray(joint, dtype=int).reshape(-1)
        local = np.asarray(local, dtype=float).reshape(-1, 3)
        B = p[0].shape[1]
        out = np.empty((3, joint.size, B))
        for j in np.unique(joint):
            idx = np.flatnonzero(joint == j)
            # (3, 3, B) x (k, 3) -> (3, k, B)
            out[:, idx, :] = np.einsum("ilb,kl->ikb", R[j], local[idx], optimize=False) + p[j][:, None, :]
        return out

    def points(self, Q: Any, joint: Any, local: Any) -> np.ndarray:
        """World positions of points fixed in joint frames.

        Args:
            Q: (B, nq) joint angles [rad].
            joint: (m,) joint index of each point (0 = fixed to the base).
            local: (m, 3) point coordinates in their joint frame [m].

        Returns:
            (B, m, 3) world positions [m].
        """
        return self.points_soa(Q, joint, local).transpose(2, 1, 0)

    def tip(self, Q: Any) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the tip frame: R (B, 3, 3) and p (B, 3) [m]."""
        R, p = self.joint_frames(Q)
        return self._tip_from(R, p)

    def _tip_from(self, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Rj = R[:, self.tip_joint]
        return Rj @ self._tip_R, p[:, self.tip_joint] + Rj @ self._tip_p

    def tip_pose(self, Q: Any) -> np.ndarray:
        """World pose of the tip frame as (B, 4, 4) homogeneous matrices."""
        R, p = self.tip(Q)
        T = np.zeros((R.shape[0], 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return T

    def tip_jacobian(self, Q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip pose and geometric Jacobian in world-aligned axes at the tip origin.

        Returns:
            R: (B, 3, 3) tip rotation; p: (B, 3) tip position [m];
            J: (B, 6, nq) with rows [v; w]: the linear velocity of the tip origin [m/s] and the angular
            velocity [rad/s] per unit joint velocity. Joints after the tip frame's joint have zero columns.
        """
        R, p = self.joint_frames(Q)
        Rt, pt = self._tip_from(R, p)
        w = np.einsum("bnij,nj->bni", R[:, 1:], self.axes)  # (B, nq, 3) world joint axes
        r = pt[:, None, :] - p[:, 1:]
        J = np.zeros((Q.shape[0] if np.ndim(Q) == 2 else 1, 6, self.nq))
        J[:, :3, :] = np.cross(w, r).transpose(0, 2, 1)
        J[:, 3:, :] = w.transpose(0, 2, 1)
        if self.tip_joint < self.nq:
            J[:, :, self.tip_joint :] = 0.0
        return Rt, pt, J
