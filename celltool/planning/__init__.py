"""celltool's planning layer: what sits between the planner plugins and the numeric motion core.

Modules (import them directly; this package imports nothing heavy on its own):

- :mod:`celltool.planning.context`: the plan context (cached IK sets, checkers and edge evaluations,
  the plan's random generators).
- :mod:`celltool.planning.search`: the generic layered search (Dijkstra / A* with lazy edges), the
  greedy walk, layer lower bounds and admissible ways.
- :mod:`celltool.planning.ik_graph`: the IK-graph planner body (``near-optimal`` and ``astar``).
- :mod:`celltool.planning.greedy`: the greedy planner body (``spline`` and ``ompl10``).
- :mod:`celltool.planning.bounds`: LB_seq, the sequence lower bound over a plan's IK graph.

The planning layer may import :mod:`celltool.motion` (the numeric core) and the host contracts
(:mod:`celltool.api`); the motion core never imports the planning layer.
"""

from __future__ import annotations
