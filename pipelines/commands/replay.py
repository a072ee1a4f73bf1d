"""``belt-monitor replay FILE.mcap [FILE.mcap ...] --out DIR``: recorded logs in, per-window parameters out."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from monitor.errors import ConfigError
from monitor.identification.settings import WindowSettings
from monitor.iotools.config import read_toml
from monitor.iotools.recording import load_topic_map
from pipelines.commands import COMMANDS, non_negative, output_directory, positive_int


def register(subparsers) -> None:
    """Add the ``replay`` subcommand."""
    parser = subparsers.add_parser(
        "replay",
        help=COMMANDS["replay"].help,
        description=(
            "Replay one or several MCAP recordings (several files of one logger replay as one "
            "time-ordered stream): rolling windows of whole periods, quality gates, identification "
            "of every window. Damaged files are replayed as far as they can be; what was lost is "
            "reported in summary.json and on stderr."
        ),
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap")
    parser.add_argument("--out", required=True, type=output_directory, metavar="DIR", help="output directory")
    parser.add_argument("--topic-map", type=Path, metavar="TOML",
                        help="[topics] table mapping other topic names to 'belt_id/channel'")
    parser.add_argument("--belt", type=Path, metavar="FILE.toml",
                        help="belt descriptions ([belt], [belts.<id>]) overriding the recording's")
    parser.add_argument("--windows", type=Path, metavar="TOML",
                        help="[windows] table of window and quality-gate settings (see monitor.identification.windower.WindowSettings)")
    parser.add_argument("--periods", type=positive_int, metavar="K", help="periods per window (default 3)")
    parser.add_argument("--baseline", type=Path, metavar="BASELINE.json",
                        help="the belts' own baselines (belt-monitor baseline fit); default: each belt judged against "
                             "its own first days (see --commission-days), else the paper's laws with alerts capped at watch")
    parser.add_argument("--commission-days", type=non_negative, default=3.0, metavar="D",
                        help="without --baseline, commission each belt on its first D days of data (default 3; "
                             "0: judge it against the paper's laws, alerts capped at watch)")
    parser.add_argument("--state", type=Path, metavar="STATE.json",
                        help="resume detection from the detection_state.json of an earlier replay")
    parser.add_argument("--no-detection", action="store_true",
                        help="identification only: no risk, alerts or report")
    parser.add_argument("--no-results-mcap", action="store_true", help="do not write results.mcap")
    parser.add_argument("--quiet", action="store_true", help="no summary on stderr")
    parser.set_defaults(func=run)


def _settings(args) -> WindowSettings:
    values = {}
    if args.windows is not None:
        data = read_toml(args.windows, "window settings")
        if set(data) - {"windows"}:
            raise ConfigError(f"{args.windows}: expected a single [windows] table")
        values.update(data.get("windows", {}))
    if args.periods is not None:
        values["periods"] = args.periods
    return WindowSettings.from_mapping(values)


def _options(args) -> dict:
    """The options of the run, as the report's provenance shows them."""
    named = {"baseline": args.baseline, "state": args.state, "belt": args.belt, "windows": args.windows,
             "topic-map": args.topic_map, "periods": args.periods}
    out = {name: str(value) for name, value in named.items() if value is not None}
    if args.baseline is None and args.state is None:
        out["commission-days"] = f"{args.commission_days:g}"
    return out


def run(args: argparse.Namespace) -> int:
    """Run the replay; exit status 0 (also when part of a damaged file was lost)."""
    from pipelines.replay import format_summary, replay

    topic_map = load_topic_map(args.topic_map) if args.topic_map is not None else None
    detector = self_commissioning = None
    if not args.no_detection:
        from monitor.detection import Detector
        from monitor.iotools.detection_files import read_baselines, read_state

        baselines = read_baselines(args.baseline) if args.baseline is not None else {}
        detector = Detector(baselines, state=read_state(args.state) if args.state is not None else None)
        if args.commission_days > 0 and args.state is None:
            # a resumed run (--state) is judged against what the first run was: its baseline.json
            from monitor.detection.self_commissioning import SelfCommissioning

            self_commissioning = SelfCommissioning(days=args.commission_days)
    elif args.baseline is not None or args.state is not None:
        raise ConfigError("--baseline and --state need detection; drop --no-detection")
    result = replay(
        args.files,
        args.out,
        topic_map=topic_map,
        belt_file=args.belt,
        settings=_settings(args),
        results_mcap=not args.no_results_mcap,
        detector=detector,
        self_commissioning=self_commissioning,
        options=_options(args),
    )
    for note in result.detection.notes if result.detection is not None else ():
        print(f"belt-monitor: caution: {note}", file=sys.stderr)
    if not args.quiet:
        print(format_summary(result), file=sys.stderr)
    return 0
