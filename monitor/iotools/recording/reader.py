"""Streaming reader of belt recordings: files in, aligned chunks per belt and segment out.

See :func:`monitor.iotools.recording.read_recordings`.
"""
from __future__ import annotations

from collections import Counter, OrderedDict, defaultdict
from operator import itemgetter
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping

import numpy as np

from monitor.errors import ConfigError, InputDataError
from monitor.identification.samples import AlignedChunk, TemperatureSamples
from monitor.iotools.recording.assemble import BeltAssembler
from monitor.iotools.recording.container import FileScan, Loss, ReadUnit, plan_units, read_unit, scan_file
from monitor.iotools.recording.limits import MAX_MESSAGE_BYTES
from monitor.iotools.recording.payload import PayloadError, decode_payload, out_of_range
from monitor.iotools.recording.summary import BeltSummary, FileSummary, RecordingReport, ReportBuilder
from monitor.iotools.recording.topics import TopicMap
from monitor.physics.description import BeltDescription

__all__ = ["RecordingReader"]

#: Route of a topic that is not a belt channel (an object of its own: no belt id can equal it).
_IGNORED = object()
_BY_TIME = itemgetter(0)
#: Messages held back for time order (MCAP chunks overlapping in time) before they are let go
#: regardless: a file whose chunks claim wrong time ranges cannot make the reader hold it all.
MAX_HELD_MESSAGES = 200_000
#: Input files open at once: a logger's hundreds of rotated files stay far below the process's
#: open-file limit (a file is opened when its next chunk is due, closed after its last one).
MAX_OPEN_FILES = 16
_ONE_SECOND = 1_000_000_000
#: Longest temperature lookahead (and series resolution): a day. Chunks are held that long after their
#: end for the temperature that follows them, so it bounds the memory of a replay too.
MAX_LOOKAHEAD_S = 86_400.0
#: Largest aligned chunk (2^24 samples: 128 MiB per channel).
MAX_CHUNK_SAMPLES = 1 << 24


def _setting(name: str, value, low, high, kind=float):
    """A reading parameter within its range, or a :class:`ConfigError` (a setting the user gave)."""
    try:
        number = kind(value)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not low <= number <= high:  # NaN fails too
        raise ConfigError(f"{name} must be between {low:g} and {high:g}, got {value!r}")
    return number


class RecordingReader:
    """Iterate over :class:`AlignedChunk` values of one or several MCAP files.

    Built by :func:`monitor.iotools.recording.read_recordings`; see there for the parameters.
    Iterating reads the files (once); :attr:`report` then holds what was found and lost.
    """

    def __init__(
        self,
        paths: Iterable[str | Path],
        topic_map: TopicMap | Mapping | None = None,
        belt_config: tuple[BeltDescription | None, dict] | None = None,
        chunk_samples: int = 1 << 18,
        temperature_lookahead_s: float = 120.0,
        temperature_resolution_s: float = 60.0,
        on_progress: Callable[[int], None] | None = None,
    ):
        self.paths = [str(p) for p in paths]
        if not self.paths:
            raise InputDataError("no input files given")
        if topic_map is None:
            topic_map = TopicMap()
        elif not isinstance(topic_map, TopicMap):
            topic_map = TopicMap(topic_map)
        self.topic_map = topic_map
        self.chunk_samples = _setting("chunk_samples", chunk_samples, 16, MAX_CHUNK_SAMPLES, int)
        self.temperature_lookahead_s = _setting("temperature_lookahead_s (a replay's temperature_max_age_s)",
                                                temperature_lookahead_s, 0.0, MAX_LOOKAHEAD_S)
        self.temperature_resolution_s = _setting("temperature_resolution_s", temperature_resolution_s, 1e-3,
                                                 MAX_LOOKAHEAD_S)
        self.on_progress = on_progress
        self.scans: list[FileScan] = [scan_file(p, i) for i, p in enumerate(self.paths)]
        self._builder = ReportBuilder()
        self._assemblers: dict[str, BeltAssembler] = {}
        self._topics: dict[str, dict[str, str]] = defaultdict(dict)
        self._routes: list[dict[int, tuple]] = [dict() for _ in self.scans]
        self._units_lost = [0] * len(self.scans)
        self._complete = False
        self._started = False
        self._log_time_mismatch = 0
        #: Messages found per channel id, per file (for the cross-check with the files' statistics).
        self._found: list[Counter] = [Counter() for _ in self.scans]
        #: Belt topics whose message encoding is not read: {topic: encoding}.
        self._unsupported: dict[str, str] = {}
        self._description_warnings: dict = defaultdict(list)
        #: Most messages held back at once for time order (bounded by MAX_HELD_MESSAGES).
        self.peak_held_messages = 0
        self._config_default, self._config_overrides = belt_config or (None, {})
        self._recorded = self._recorded_descriptions()
        for scan in self.scans:
            for channel in scan.channels.values():
                self._route(scan, channel.id)
        self._check_has_belt_channels(early=True)

    # -- descriptions ----------------------------------------------------------------------
    def _recorded_descriptions(self) -> dict:
        """The 'belt' metadata records: no CRC protects them, so they never refuse a recording.

        An unknown key is ignored, a damaged or impossible value takes the default, records that
        disagree keep the first: each with a warning (:meth:`BeltDescription.from_metadata`).
        """
        named: dict[str, tuple[BeltDescription, str]] = {}
        unnamed: tuple[BeltDescription, str] | None = None
        for scan in self.scans:
            for name, values in scan.metadata:
                if name != "belt":
                    continue
                description, notes = BeltDescription.from_metadata(values)
                belt_id = description.belt_id if "belt_id" in values else None
                for note in notes:
                    self._description_warnings[belt_id].append(f"{scan.path}: 'belt' metadata record: {note}")
                if belt_id is None:
                    if unnamed is not None and unnamed[0] != description:
                        self._description_warnings[None].append(
                            f"'belt' records without belt_id disagree in {unnamed[1]} and {scan.path}; the first is used")
                        continue
                    unnamed = (description, scan.path)
                    continue
                known = named.get(belt_id)
                if known is not None and known[0] != description:
                    self._description_warnings[belt_id].append(
                        f"belt {belt_id} is described differently in {known[1]} and {scan.path}; the first is used")
                    continue
                named.setdefault(belt_id, (description, scan.path))
        return {"named": named, "unnamed": unnamed}

    def description(self, belt_id: str) -> tuple[BeltDescription, str]:
        """The description used for a belt, and where it came from."""
        named, unnamed = self._recorded["named"], self._recorded["unnamed"]
        if belt_id in named:
            base, source = named[belt_id][0], "recording"
        elif unnamed is not None:
            base, source = unnamed[0], "recording"
        elif self._config_default is not None:
            base, source = self._config_default, "config"
        else:
            base, source = BeltDescription(), "default"
        base = BeltDescription(belt_id, base.belt_type, base.geometry, base.cords)
        override = self._config_overrides.get(belt_id)
        if override:
            base = BeltDescription.from_mapping({**override, "belt_id": belt_id}, error=ConfigError, base=base)
            source = "config" if source in ("default", "config") else "recording+config"
        return base, source

    # -- routing ---------------------------------------------------------------------------
    def _route(self, scan: FileScan, channel_id: int):
        routes = self._routes[scan.index]
        route = routes.get(channel_id)
        if route is not None:
            return route
        info = scan.channels.get(channel_id)
        if info is None:
            return None
        target = self.topic_map.lookup(info.topic)
        if target is None:
            route = (_IGNORED, info.topic)
            self._builder.ignore(info.topic, "not a belt channel")
        elif info.message_encoding != "json":
            encoding = info.message_encoding[:40]
            reason = f"belt channel with message encoding {encoding!r}, which is not supported (only json)"
            self._builder.warn(f"topic {info.topic}: {reason}: ignored")
            self._unsupported.setdefault(info.topic, encoding)
            self._builder.ignore(info.topic, reason)
            route = (_IGNORED, info.topic)
        else:
            belt_id, channel = target
            known = self._topics[belt_id].get(channel)
            if known is not None and known != info.topic:
                self._builder.warn(f"belt {belt_id} {channel}: topics {known} and {info.topic} are merged")
            self._topics[belt_id][channel] = info.topic
            route = (belt_id, channel, info.topic)
        routes[channel_id] = route
        return route

    def _check_has_belt_channels(self, early: bool) -> None:
        if self._topics:
            return
        if early and not all(scan.complete and scan.channels for scan in self.scans):
            return  # channels may still appear inside chunks of a damaged or unusual file
        topics = sorted({c.topic for scan in self.scans for c in scan.channels.values()})
        names = _names(self.paths)
        if self._unsupported:
            unsupported = sorted(self._unsupported)
            encodings = ", ".join(sorted(set(self._unsupported.values())))
            shown = ", ".join(t[:60] for t in unsupported[:4]) + (", ..." if len(unsupported) > 4 else "")
            raise InputDataError(f"{names}: the belt channels ({shown}) have message encoding {encodings}, "
                                 "which is not supported (belt channels must be json, docs/contract.md)")
        shown = ", ".join(t[:60] for t in topics[:6]) + (", ..." if len(topics) > 6 else "")
        found = f"; topics found: {shown}" if topics else "; no topics at all"
        raise InputDataError(
            f"{names}: no belt channels (expected /belt/<belt_id>/tension and /displacement){found}"
        )

    # -- reading ---------------------------------------------------------------------------
    def __iter__(self) -> Iterator[AlignedChunk]:
        if self._started:
            raise RuntimeError("a RecordingReader can be iterated only once")
        self._started = True
        return self._read()

    def _assembler(self, belt_id: str) -> BeltAssembler:
        assembler = self._assemblers.get(belt_id)
        if assembler is None:
            assembler = BeltAssembler(
                belt_id, self.chunk_samples, self.temperature_lookahead_s, self.temperature_resolution_s
            )
            self._assemblers[belt_id] = assembler
        return assembler

    def _read(self) -> Iterator[AlignedChunk]:
        for scan in self.scans:
            self._builder.losses.extend(scan.losses)
            self._builder.warnings.extend(scan.conflicts)
        units = plan_units(self.scans)
        last_unit = {unit.file_index: i for i, unit in enumerate(units)}
        handles = _OpenFiles([scan.path for scan in self.scans], MAX_OPEN_FILES)
        pending: dict[tuple[str, str], list] = defaultdict(list)
        emitted = False
        try:
            for i, unit in enumerate(units):
                self._read_unit(handles.get(unit.file_index), unit, pending)
                if last_unit[unit.file_index] == i:
                    handles.close(unit.file_index)
                watermark = units[i + 1].start_ns if i + 1 < len(units) else None
                for chunk in self._release(pending, watermark):
                    emitted |= chunk.n_samples > 0
                    yield chunk
                if self.on_progress is not None:
                    self.on_progress(unit.data_length)
            for chunk in self._release(pending, None):
                emitted |= chunk.n_samples > 0
                yield chunk
        finally:
            handles.close_all()
        self._check_statistics()
        self._complete = True
        if not emitted:
            self._raise_nothing_usable()

    def _check_statistics(self) -> None:
        """Fewer messages on a belt channel than the file's statistics list is a loss (unless other losses
        of that file explain it: a chunk lost holds messages too)."""
        builder = self._builder
        for scan in self.scans:
            counts = getattr(scan.summary, "channel_counts", None)
            if not counts or any(loss.file == scan.path for loss in builder.losses):
                continue
            found = self._found[scan.index]
            for channel_id, listed in sorted(counts.items()):
                if found[channel_id] >= listed:
                    continue
                route = self._route(scan, channel_id)
                if route is None:
                    continue
                if route[0] is _IGNORED:
                    builder.warn(f"{scan.path}: {route[1]}: the file's statistics list {listed} messages, "
                                 f"{found[channel_id]} were found (an ignored topic)")
                    continue
                builder.losses.append(Loss(scan.path, "missing_messages",
                                           f"{route[2]}: the file's statistics list {listed} messages, only "
                                           f"{found[channel_id]} were found", 0, 0))

    def _read_unit(self, handle, unit: ReadUnit, pending: dict) -> None:
        scan = self.scans[unit.file_index]
        content = read_unit(handle, unit, scan.path)
        if content.loss is not None:
            self._builder.losses.append(content.loss)
            self._units_lost[unit.file_index] += 1 if not content.messages else 0
        for schema in content.schemas:
            scan.register_schema(schema)
        for channel in content.channels:
            scan.register_channel(channel)
        routes = self._routes[unit.file_index]
        data = content.data
        builder = self._builder
        ignored = builder.ignored_topics
        undefined = 0
        found = self._found[unit.file_index]
        decoded: dict[tuple, list] = defaultdict(list)
        for channel_id, log_time, start, end in content.messages:
            found[channel_id] += 1
            route = routes.get(channel_id) or self._route(scan, channel_id)
            if route is None:
                undefined += 1
                continue
            if route[0] is _IGNORED:
                ignored[route[1]] = ignored.get(route[1], 0) + 1
                continue
            builder.messages += 1
            if end - start > MAX_MESSAGE_BYTES:  # refused before it is copied
                builder.invalid(route[2], "too_large", f"{end - start} bytes")
                continue
            try:
                t0, fs, values = decode_payload(data[start:end])
            except PayloadError as err:
                builder.invalid(route[2], err.reason, err.detail)
                continue
            if not -_ONE_SECOND < log_time - t0 < _ONE_SECOND:
                self._log_time_mismatch += 1
            decoded[route].append((t0, fs, values, log_time))
        for route, messages in decoded.items():
            pending[route[0], route[1]].extend(self._in_range(route, messages))
        if undefined:
            builder.losses.append(Loss(scan.path, "undefined_channel", f"{undefined} message(s) at byte {unit.offset} refer to a channel never defined; skipped", unit.offset, 0, unit.start_ns, unit.end_ns))

    def _in_range(self, route: tuple, messages: list) -> list:
        """The messages whose samples lie in their channel's physical range; the others counted invalid.

        All the unit's samples of the channel are checked at once; one by one only when some fail.
        """
        channel = route[1]
        blocks = [m[2] for m in messages if m[1] > 0]
        scalars = np.fromiter((m[2] for m in messages if m[1] == 0), dtype=np.float64)
        if out_of_range(channel, scalars) is None and (
                not blocks or out_of_range(channel, blocks[0] if len(blocks) == 1 else np.concatenate(blocks)) is None):
            return messages
        kept = []
        for message in messages:
            why = out_of_range(channel, message[2])
            if why is None:
                kept.append(message)
            else:
                self._builder.invalid(route[2], "value_out_of_range", why)
        return kept

    def _release(self, pending: dict, watermark: int | None) -> Iterator[AlignedChunk]:
        split = {}
        for key, messages in pending.items():
            if watermark is None:
                split[key] = (messages, [])
            else:
                ready = [m for m in messages if m[3] < watermark]
                split[key] = (ready, [m for m in messages if m[3] >= watermark] if len(ready) < len(messages) else [])
        held_now = sum(len(held) for _, held in split.values())
        if held_now > MAX_HELD_MESSAGES:
            self._builder.warn(f"more than {MAX_HELD_MESSAGES} messages out of log-time order (chunks overlap in time "
                               "or claim wrong time ranges); read in file order, late samples dropped")
            split = {key: (ready + held, []) for key, (ready, held) in split.items()}
            held_now = 0
        self.peak_held_messages = max(self.peak_held_messages, held_now)
        for (belt_id, channel), (ready, held) in split.items():
            if held:
                pending[belt_id, channel] = held
            else:
                del pending[belt_id, channel]
            if ready:
                ready.sort(key=_BY_TIME)
                self._assembler(belt_id).push(channel, ready)
        for belt_id in self._topics:
            assembler = self._assembler(belt_id)
            yield from assembler.advance(watermark)

    def _raise_nothing_usable(self) -> None:
        names = _names(self.paths)
        losses = self._builder.losses
        if not self._topics and losses:
            more = f" (and {len(losses) - 1} more damaged part(s))" if len(losses) > 1 else ""
            raise InputDataError(f"{names}: no belt data could be read: {losses[0].detail}{more}")
        self._check_has_belt_channels(early=False)
        report = self.report
        problems = []
        for belt in report.belts.values():
            missing = [c for c in ("tension", "displacement") if not belt.samples.get(c)]
            if missing:
                problems.append(f"belt {belt.belt_id} has no usable {' or '.join(missing)} samples")
            elif not belt.aligned_samples:
                problems.append(f"belt {belt.belt_id}: tension and displacement never overlap in time")
        invalid = sum(sum(r.values()) for r in report.invalid_messages.values())
        if invalid:
            problems.append(f"{invalid} invalid message(s) skipped")
        if report.losses:
            problems.append(f"{len(report.losses)} damaged part(s): {report.losses[0].detail}")
        raise InputDataError(f"{names}: no usable belt data ({'; '.join(problems) or 'no samples'})")

    # -- report ----------------------------------------------------------------------------
    @property
    def report(self) -> RecordingReport:
        """What was found, used and lost so far (final once iteration has ended).

        Reading it changes nothing: the per-belt warnings are derived anew each time.
        """
        belts = {}
        warnings = list(self._builder.warnings)
        for belt_id in sorted(self._topics):
            description, source = self.description(belt_id)
            assembler = self._assemblers.get(belt_id)
            streams = assembler.channels if assembler else {}
            samples = {c: s.accepted for c, s in streams.items()}
            if assembler is not None:
                samples["temperature"] = assembler.temperature_count
            firsts = [s.first_ns for s in streams.values() if s.first_ns is not None]
            lasts = [s.last_ns for s in streams.values() if s.last_ns is not None]
            notes = self._description_warnings.get(belt_id if belt_id in self._recorded["named"] else None, [])
            warnings.extend(note for note in notes if note not in warnings)
            belts[belt_id] = BeltSummary(
                belt_id=belt_id,
                description=description,
                description_source=source,
                topics=dict(self._topics[belt_id]),
                samples=samples,
                repeated={c: s.repeated for c, s in streams.items()},
                conflicting={c: s.conflicting for c, s in streams.items()},
                overlapping={c: s.overlapping for c, s in streams.items()},
                segments=assembler.segments if assembler else 0,
                aligned_samples=assembler.aligned_samples if assembler else 0,
                first_ns=min(firsts) if firsts else None,
                last_ns=max(lasts) if lasts else None,
                temperature=assembler.temperature_series if assembler else TemperatureSamples.empty(),
                temperature_invalid=assembler.temperature_invalid if assembler else 0,
                peak_buffered_samples=assembler.peak_buffered_samples if assembler else 0,
                description_warnings=tuple(notes),
            )
            if "temperature" not in self._topics[belt_id]:
                warnings.append(f"belt {belt_id}: no temperature topic; windows are flagged 'absent'")
            if source == "default":
                warnings.append(f"belt {belt_id}: no 'belt' metadata record; ST1600 specimen defaults used")
        for belt_id in sorted(self._recorded["named"]):
            if belt_id not in self._topics:
                warnings.extend(self._description_warnings.get(belt_id, []))
                warnings.append(f"'belt' metadata record of belt {belt_id}, which has no channels in the recording: unused")
        if self._log_time_mismatch:
            warnings.append(f"{self._log_time_mismatch} message(s) have a log_time more than 1 s from their "
                            "timestamp; reading follows log_time, samples their timestamps")
        files = tuple(
            FileSummary(scan.path, scan.size, scan.complete, len(scan.units) + scan.missing_units,
                        self._units_lost[scan.index] + scan.missing_units)
            for scan in self.scans
        )
        b = self._builder
        return RecordingReport(
            files=files,
            belts=belts,
            ignored_topics=dict(sorted(b.ignored_topics.items())),
            ignored_reasons=dict(sorted(b.ignored_reasons.items())),
            losses=tuple(b.losses),
            invalid_messages={t: dict(r) for t, r in b.invalid_messages.items()},
            invalid_examples=dict(b.invalid_examples),
            warnings=tuple(warnings),
            messages=b.messages,
            complete=self._complete,
        )


def _names(paths: list[str]) -> str:
    """The files, for a one-line message (a logger's hundreds of rotated files shown as a few)."""
    shown = ", ".join(Path(p).name[:80] for p in paths[:3])
    return shown + (f" and {len(paths) - 3} more" if len(paths) > 3 else "")


class _OpenFiles:
    """Handles of the input files, opened when first needed; at most ``limit`` open at once
    (the least recently used is closed to make room)."""

    def __init__(self, paths: list[str], limit: int):
        self._paths = paths
        self._limit = max(int(limit), 1)
        self._open: OrderedDict[int, object] = OrderedDict()

    def get(self, index: int):
        handle = self._open.pop(index, None)
        if handle is None:
            if len(self._open) >= self._limit:
                self._open.popitem(last=False)[1].close()
            try:
                handle = open(self._paths[index], "rb")
            except OSError as exc:
                raise InputDataError(f"{self._paths[index]}: cannot be opened for reading ({exc.strerror})") from None
        self._open[index] = handle
        return handle

    def close(self, index: int) -> None:
        handle = self._open.pop(index, None)
        if handle is not None:
            handle.close()

    def close_all(self) -> None:
        while self._open:
            self._open.popitem()[1].close()
