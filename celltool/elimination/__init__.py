"""Hierarchical elimination: the upper level of the bilevel problem (see docs/elimination.md).

- :mod:`celltool.elimination.geometry`: joint placements from module data, memoized by prefix;
- :mod:`celltool.elimination.criteria`: the criterion contract and the built-in chain;
- :mod:`celltool.elimination.chain`: screening a block of the design space (stages 1-4);
- :mod:`celltool.elimination.bound`: the branch and bound over the survivors (stages 5-6).
"""
