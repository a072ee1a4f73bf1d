"""Reading on the second core: a recording reader run in a child process while this one works.

Decompressing, decoding and aligning a recording is most of what its replay costs besides
identification. :class:`PrefetchingReader` runs a scanned
:class:`~monitor.iotools.recording.reader.RecordingReader` in a forked child process, which sends
its aligned chunks through a pipe as it makes them; the parent identifies (and detects) the
chunks already sent meanwhile. The pipe holds little, so the child waits when it is ahead and
memory stays bounded as for the reader alone. Chunks, their order, the belts' descriptions and
the final :class:`~monitor.iotools.recording.summary.RecordingReport` are those of the reader
itself: a replay through it gives the same outputs.

Where processes cannot be forked (not POSIX), the reader is iterated in this process.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Iterator

from monitor.identification.samples import AlignedChunk
from monitor.iotools.recording.reader import RecordingReader
from monitor.iotools.recording.summary import RecordingReport
from monitor.physics.description import BeltDescription

__all__ = ["PrefetchingReader", "can_prefetch"]

#: Aligned samples gathered in the child before they are sent (fewer, larger messages).
_BATCH_SAMPLES = 1 << 18


def can_prefetch() -> bool:
    """Whether this platform can run the reader in a forked child process."""
    return hasattr(os, "fork") and sys.platform != "darwin" and "fork" in multiprocessing.get_all_start_methods()


class PrefetchingReader:
    """Iterates a :class:`RecordingReader`'s chunks, read by a child process (module docstring).

    Parameters
    ----------
    reader : RecordingReader
        Scanned and not yet iterated.

    Attributes
    ----------
    paths, scans : list
        Those of ``reader``.
    on_progress : callable or None
        Called with the bytes of each chunk read (in this process).
    """

    def __init__(self, reader: RecordingReader):
        self._reader = reader
        self.paths = reader.paths
        self.scans = reader.scans
        self.on_progress = reader.on_progress
        self._report: RecordingReport | None = None

    @property
    def temperature_lookahead_s(self) -> float:
        return self._reader.temperature_lookahead_s

    def description(self, belt_id: str) -> tuple[BeltDescription, str]:
        """The description used for a belt, and where it came from (from the files' metadata)."""
        return self._reader.description(belt_id)

    @property
    def report(self) -> RecordingReport:
        """What the reading found, used and lost (final once iteration has ended)."""
        return self._report if self._report is not None else self._reader.report

    def __iter__(self) -> Iterator[AlignedChunk]:
        if not can_prefetch():
            self._reader.on_progress = self.on_progress
            yield from self._reader
            self._report = self._reader.report
            return
        context = multiprocessing.get_context("fork")
        receive, send = context.Pipe(duplex=False)
        child = context.Process(target=_produce, args=(self._reader, send), daemon=True)
        child.start()
        send.close()
        try:
            while True:
                try:
                    kind, payload = receive.recv()
                except EOFError:
                    raise RuntimeError(f"the reading process ended unexpectedly (exit {child.exitcode})") from None
                if kind == "chunks":
                    yield from payload
                elif kind == "progress":
                    if self.on_progress is not None:
                        self.on_progress(payload)
                elif kind == "done":
                    self._report = payload
                    return
                else:  # "error": raised here as the child raised it
                    raise payload
        finally:
            receive.close()
            if child.is_alive():
                child.terminate()
            child.join()


def _produce(reader: RecordingReader, send) -> None:
    """The child: iterate the reader and send what it gives (chunks in batches, progress, the report)."""
    try:
        reader.on_progress = lambda n: send.send(("progress", n))
        batch, samples = [], 0
        for chunk in reader:
            batch.append(chunk)
            samples += chunk.n_samples
            if samples >= _BATCH_SAMPLES or chunk.final:
                send.send(("chunks", batch))
                batch, samples = [], 0
        if batch:
            send.send(("chunks", batch))
        send.send(("done", reader.report))
    except BaseException as exc:  # noqa: BLE001 - every failure travels to the parent, which raises it
        try:
            send.send(("error", exc))
        except Exception:  # noqa: BLE001 - not picklable: its text is enough
            send.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    finally:
        send.close()
        os._exit(0)  # no clean-up of the parent's state inherited by the fork
