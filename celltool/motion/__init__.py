"""celltool's motion core: the shared machinery the motion-level planners are built from.

Modules (import them directly; this package imports nothing heavy on its own):

- :mod:`celltool.motion.kinematics`: batched forward kinematics and Jacobians of serial chains.
- :mod:`celltool.motion.ways`: endless rotation, the 2^nq ways of an edge and their end values.
- :mod:`celltool.motion.bounds`: exact rest-to-rest minimum time and the paper's A* heuristic.
- :mod:`celltool.motion.trajectory`: the ``Trajectory`` protocol, splines, trapezoids, concatenation.
- :mod:`celltool.motion.vpsto`: VP-STO trajectory optimization (via-point splines and CMA-ES), batched.
- :mod:`celltool.motion.ik`: batched damped-least-squares inverse kinematics with restarts.
- :mod:`celltool.motion.check`, :mod:`celltool.motion.validate`: batched and dense validity checks.
- :mod:`celltool.motion.retime`, :mod:`celltool.motion.aitstar`: TOPP-RA retiming, AIT* path planning.

Conventions: SI units (rad, rad/s, rad/s^2, s, N m); configurations are float64 rows, ``(B, nq)``.
"""

from __future__ import annotations
