"""The executors' feedback contract: the next job is drawn only when a slot frees, after the results
before it were yielded, so a job source may depend on them (the elimination's branch and bound)."""

from __future__ import annotations

import pytest

from celltool.parallel import LocalExecutor


@pytest.mark.parametrize("workers", [1, 2])
def test_imap_draws_a_job_only_after_a_slot_freed(workers: int) -> None:
    window = workers
    seen: list[int] = []
    drawn_after: list[int] = []

    def jobs():
        for j in range(12):
            drawn_after.append(len(seen))
            yield -j

    with LocalExecutor(workers) as ex:
        for _, value in ex.imap(abs, jobs(), window=window):
            seen.append(value)
    assert sorted(seen) == list(range(12))
    # job j starts only after j - window + 1 results were handed back (at most `window` in flight)
    assert all(drawn_after[j] >= j - window + 1 for j in range(12))
    assert drawn_after[:window] == [0] * window  # the first window starts at once
