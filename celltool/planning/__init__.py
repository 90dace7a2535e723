"""celltool's planning layer: what sits between the planner plugins and the numeric motion core.

Modules (import them directly; this package imports nothing heavy on its own):

- :mod:`celltool.planning.context`: the plan context (cached IK sets, checkers and edge evaluations).
- :mod:`celltool.planning.search`: the layered IK-graph searches and the shared planner bodies.
"""

from __future__ import annotations
