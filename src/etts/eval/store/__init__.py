"""The results store of a run directory and everything that reads or guards it.

`results` (the SQLite store, its schema version), `records` (step records as JSON), `rows` and
`reader` (`read_run`: the typed rows every reader of a store uses), `episode_config` and
`binding` (a store bound to its arms' configs), `lock` (one writer per store), `damage` (what is
wrong with a damaged store) and `recover` (`etts recover`), `provenance` (the software a store's
episodes came from), `files` (atomic writes). Nothing here imports the runners or the report.
"""

from etts.eval.store.damage import StoreError
from etts.eval.store.reader import Run, read_run
from etts.eval.store.results import SCHEMA_VERSION, VERSION_KEY, EpisodeKey, EpisodeResult, ResultsStore

__all__ = [
    "SCHEMA_VERSION", "VERSION_KEY", "EpisodeKey", "EpisodeResult", "ResultsStore", "Run", "StoreError", "read_run",
]
