"""``belt-monitor discover INPUT --out DIR [--model FILE]``: find where the model and the data disagree."""
from __future__ import annotations

from monitor.discovery import Discovery, TimeSeriesRecord
from monitor.iotools.config import load_belt_file
from monitor.iotools.discovery import load_input, load_model, parse_column_mapping
from monitor.physics.description import BeltDescription
from monitor.reports.discovery import gap_text, write_discovery
from pipelines.belt_options import add_belt_options, belt_from_args
from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "discover",
        help=COMMANDS["discover"].help,
        description=(
            "Fit the base model (Kelvin cords and one standard linear solid with constant parameters, "
            "or a law given with --model) to a recording or a sweep of moduli, measure its disagreement "
            "on held-out runs or temperatures, and add effects of the library one at a time while they "
            "reduce the held-out gap significantly. Writes DIR/discovery.json, DIR/model.json (the discovered "
            "model: base, effects, fitted parameters with their covariance; for simulate --model and discover "
            "--model) and DIR/report.html."
        ),
        epilog=(
            "The belt options describe the belt of a lab CSV, and of a recording that does not describe its own "
            "(as in replay: a recording's 'belt' metadata wins; [belts.<id>] tables of --belt FILE override it)."
        ),
    )
    p.add_argument("input", metavar="INPUT",
                   help="a recording (.mcap), a lab CSV (time_s, displacement_mm, tension_N [, temperature_C, run]) "
                        "or a sweep CSV (frequency_Hz, temperature_C, storage_MPa, loss_MPa [, amplitude_mm])")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--model", metavar="FILE",
                   help="start from this model instead of a fitted standard linear solid: a discovered model "
                        "(DIR/model.json of an earlier discover: its effects are refitted and not offered again), "
                        "a JSON file holding a combined law (CombinedLaw.to_dict(), at the top level or under "
                        "'law'), or 'paper' / 'paper-printed' for the paper's ST1600 law")
    p.add_argument("--columns", metavar="NAME=COL,...",
                   help="column mapping of a sweep export, e.g. frequency_Hz=f,storage_MPa=E_stor,loss_MPa=E_loss,"
                        "temperature_C=T (the Netzsch EPLEXOR export is recognised without it)")
    p.add_argument("--belt-id", metavar="ID", help="belt of a recording that holds several")
    p.add_argument("--max-effects", type=int, metavar="N",
                   help="stop after N effects added (default: while significant)")
    add_belt_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from monitor.discovery import DiscoveredModel

    belt = belt_from_args(args)
    overrides = load_belt_file(args.belt)[1] if args.belt else {}
    model = load_model(args.model) if args.model else None
    data = load_input(args.input, parse_column_mapping(args.columns), belt=belt if belt != BeltDescription() else None,
                      belt_id=args.belt_id, belt_overrides=overrides)
    if isinstance(model, DiscoveredModel):
        model.require("time" if isinstance(data, TimeSeriesRecord) else "sweep", f"{args.input}")
        discovery = Discovery(start=model, max_effects=args.max_effects)
    else:
        discovery = Discovery(law=model, max_effects=args.max_effects)
    result = discovery.fit(data)
    paths = write_discovery(result, data, args.out)
    kind = "runs" if isinstance(data, TimeSeriesRecord) else "points"
    size = len(data.runs) if isinstance(data, TimeSeriesRecord) else len(data)
    started = f" (started from {', '.join(model.effects) or 'its base'})" if isinstance(model, DiscoveredModel) else ""
    print(f"{data.source}: {size} {kind}; effects found{started}: {', '.join(result.effects) or 'none'}")
    print(f"held-out gap {gap_text(result.domain, result.gap_before)} -> {gap_text(result.domain, result.gap_after)} "
          f"({result.gap_metric['name']})")
    print(f"wrote {paths['json']}, {paths['model']} and {paths['report']}")
    return 0
