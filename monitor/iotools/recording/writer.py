"""Writing belt recordings (MCAP, docs/contract.md), atomically.

A :class:`RecordingWriter` writes a recording in the contract's format: JSON messages on one
channel per topic, the JSON schemas of :data:`monitor.iotools.recording.payload.SCHEMAS`, a
``belt`` metadata record per belt (its description as strings), chunked and compressed, with
the ``mcap`` library's summary and indexes. The file is written through
:func:`monitor.iotools.files.atomic_output`: it appears at its path, complete, when the ``with``
block ends normally; an exception in the block removes it and leaves the path as it was.

Examples
--------
>>> with RecordingWriter(path, "belt.PackedBlock") as out:            # doctest: +SKIP
...     channels = out.add_belt(description)
...     out.add_message(channels["tension"], t_ns, encode_packed(t_ns, 20.0, values))
"""
from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import Iterable

from mcap.writer import CompressionType, Writer

from monitor.iotools.files import atomic_output
from monitor.iotools.recording.payload import SCHEMAS
from monitor.physics.description import BeltDescription

__all__ = ["RecordingWriter", "COMPRESSIONS"]

#: Chunk compressions by name.
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_SCALAR = "belt.Scalar"


class RecordingWriter:
    """A belt recording being written; use it as a context manager.

    On entering, two schemas are registered in this order: ``shape``, for the belts' tension
    and displacement channels, and ``belt.Scalar``, for temperature and other scalar topics
    (when ``shape`` is ``belt.Scalar`` too, it is registered twice, one per role).

    Parameters
    ----------
    path : path
        The file to write (created or replaced); its directory must exist.
    shape : str
        Message shape of the tension and displacement channels: ``belt.Scalar``,
        ``belt.Block`` or ``belt.PackedBlock`` (a key of ``SCHEMAS``).
    compression : str
        ``zstd``, ``lz4`` or ``none`` (:data:`COMPRESSIONS`).
    chunk_bytes : int
        Uncompressed size at which a chunk is closed.
    library : str
        The writer named in the MCAP header.

    Attributes
    ----------
    channels : dict
        Channel id by topic, of the channels registered so far.
    """

    def __init__(self, path: str | Path, shape: str = "belt.PackedBlock", *, compression: str = "zstd",
                 chunk_bytes: int = 1 << 20, library: str = "belt-monitor"):
        if shape not in SCHEMAS:
            raise ValueError(f"shape must be one of {', '.join(SCHEMAS)}, got {shape!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
        self.path = Path(path)
        self.shape = shape
        self.compression = compression
        self.chunk_bytes = int(chunk_bytes)
        self.library = library
        self.channels: dict[str, int] = {}
        self._writer: Writer | None = None
        self._stack: ExitStack | None = None
        self._samples_schema = self._scalar_schema = 0

    def __enter__(self) -> "RecordingWriter":
        if self._stack is not None:
            raise RuntimeError(f"{self.path}: the writer is already open")
        with ExitStack() as stack:
            tmp = stack.enter_context(atomic_output(self.path))
            handle = stack.enter_context(open(tmp, "wb"))
            writer = Writer(handle, chunk_size=self.chunk_bytes, compression=COMPRESSIONS[self.compression])
            writer.start(profile="", library=self.library)
            self._writer = writer
            stack.callback(self._forget)
            stack.push(self._finish)  # runs first on leaving: finish only when nothing failed
            self._samples_schema = writer.register_schema(self.shape, "jsonschema", SCHEMAS[self.shape])
            self._scalar_schema = writer.register_schema(_SCALAR, "jsonschema", SCHEMAS[_SCALAR])
            self._stack = stack.pop_all()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        stack, self._stack = self._stack, None
        return bool(stack.__exit__(exc_type, exc, tb))

    def _finish(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self._writer.finish()
        return False

    def _forget(self) -> None:
        self._writer = None

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise RuntimeError(f"{self.path}: the writer is not open (use it in a with block)")
        return self._writer

    def add_belt(self, description: BeltDescription) -> dict[str, int]:
        """The ``belt`` metadata record of a belt, and its channels.

        Registers ``/belt/<belt_id>/tension`` and ``/belt/<belt_id>/displacement`` (schema
        ``shape``) and ``/belt/<belt_id>/temperature`` (``belt.Scalar``).

        Returns
        -------
        dict
            Channel id by channel name (``tension``, ``displacement``, ``temperature``).
        """
        writer = self._open_writer()
        writer.add_metadata("belt", description.to_strings())
        prefix = f"/belt/{description.belt_id}"
        return {
            "tension": self._register(f"{prefix}/tension", self._samples_schema),
            "displacement": self._register(f"{prefix}/displacement", self._samples_schema),
            "temperature": self._register(f"{prefix}/temperature", self._scalar_schema),
        }

    def add_topic(self, topic: str, shape: str = _SCALAR) -> int:
        """Register a JSON channel on ``topic`` (e.g. a logger's own diagnostics) and return its id.

        ``shape`` is ``belt.Scalar`` (the scalar schema) or the writer's ``shape``.
        """
        if shape == _SCALAR:
            return self._register(topic, self._scalar_schema)
        if shape == self.shape:
            return self._register(topic, self._samples_schema)
        raise ValueError(f"shape must be {_SCALAR} or {self.shape}, got {shape!r}")

    def _register(self, topic: str, schema_id: int) -> int:
        writer = self._open_writer()
        if topic in self.channels:
            raise ValueError(f"{self.path}: topic {topic} is already registered")
        self.channels[topic] = writer.register_channel(topic, "json", schema_id)
        return self.channels[topic]

    def add_message(self, channel: int, log_time_ns: int, payload: bytes) -> None:
        """Add one message on the channel of id ``channel``; its publish time is its log time (ns
        since the Unix epoch)."""
        self._open_writer().add_message(channel, log_time_ns, payload, log_time_ns)

    def add_messages(self, messages: Iterable[tuple[int, int, bytes]]) -> None:
        """Add ``(log_time_ns, channel, payload)`` messages, in the order given."""
        add = self._open_writer().add_message
        for log_time_ns, channel, payload in messages:
            add(channel, log_time_ns, payload, log_time_ns)
