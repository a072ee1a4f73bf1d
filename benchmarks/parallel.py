"""Cases of a benchmark on worker processes."""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def map_cases(run, cases, jobs: int) -> list:
    """``[run(case) for case in cases]``, on ``jobs`` worker processes when ``jobs`` > 1 (results in order)."""
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            return list(pool.map(run, cases))
    return [run(case) for case in cases]
