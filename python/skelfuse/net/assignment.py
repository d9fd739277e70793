"""Optimal assignment (the Hungarian problem) for matching bodies to people, from the Rust core
(``skelfuse_core::association::assignment``, shortest augmenting paths with potentials: exact, and
microseconds for the few bodies a camera sees).

* :func:`linear_sum_assignment` ``(cost float[N, M]) -> (rows int64[P], cols int64[P])``: a
  minimum-cost matching of min(N, M) pairs sorted by row, like ``scipy.optimize.linear_sum_assignment``;
  costs must be finite (:class:`~skelfuse.InputValueError` otherwise);
* :func:`gated_assignment` ``(cost, gate)``: never pairs entries with ``cost > gate`` or non-finite
  ones (they stay unassigned on both sides); the cheapest of the matchings with the most allowed pairs;
* :func:`gated_assignment_per_group` ``(cost, group int64[N], gate) -> int64[N]``: one gated
  assignment per group of rows (the bodies of one camera), the column of each row or −1.
"""

from __future__ import annotations

from .._core import gated_assignment, gated_assignment_per_group, linear_sum_assignment

__all__ = ["linear_sum_assignment", "gated_assignment", "gated_assignment_per_group"]
