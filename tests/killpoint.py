"""Kill tests' driver: run ``belt-monitor`` with the store's commit protocol stopped at a step.

``python -m tests.killpoint STEP ARGS...`` runs the command line with ``ARGS`` and kills the
process (SIGKILL, no clean-up) when the results store reaches the checkpoint ``STEP``
(:data:`monitor.store.CHECKPOINTS`). The hook is injected here, by the tests; the production
code only calls :attr:`monitor.store.ResultsStore.checkpoint`, which does nothing.
"""
from __future__ import annotations

import os
import signal
import sys

from monitor.store import CHECKPOINTS, ResultsStore


def kill_at(step: str):
    """A checkpoint hook that kills this process at ``step``."""
    if step not in CHECKPOINTS:
        raise SystemExit(f"unknown checkpoint {step!r}; known: {', '.join(CHECKPOINTS)}")

    def checkpoint(name: str) -> None:
        if name == step:
            os.kill(os.getpid(), signal.SIGKILL)

    return checkpoint


if __name__ == "__main__":
    ResultsStore.checkpoint = staticmethod(kill_at(sys.argv[1]))
    from pipelines.cli import main

    sys.exit(main(sys.argv[2:]))
