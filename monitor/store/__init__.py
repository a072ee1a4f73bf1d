"""The results store of scheduled jobs (see :mod:`monitor.store.results`)."""
from monitor.store.commit import CHECKPOINTS, StagedRun, StoreWriteError
from monitor.store.compaction import CompactionReport
from monitor.store.layout import DATA_KINDS, KINDS, LAYOUT_VERSION, LOG_KINDS, Head
from monitor.store.ledger import FileRecord, InputFile, LedgerPlan
from monitor.store.results import ResultsStore, StoreView

__all__ = ["ResultsStore", "StagedRun", "StoreWriteError", "KINDS", "DATA_KINDS", "LOG_KINDS", "LAYOUT_VERSION", "CHECKPOINTS", "Head",
           "FileRecord", "InputFile", "LedgerPlan", "CompactionReport", "StoreView"]
