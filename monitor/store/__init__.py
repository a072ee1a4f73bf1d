"""The results store of scheduled jobs (see :mod:`monitor.store.results`)."""
from monitor.store.results import CHECKPOINTS, KINDS, MANIFEST_VERSION, ResultsStore, StagedRun

__all__ = ["ResultsStore", "StagedRun", "KINDS", "MANIFEST_VERSION", "CHECKPOINTS"]
