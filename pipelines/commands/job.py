"""``belt-monitor job run JOB.toml``: process what is new since the last run."""
from __future__ import annotations

import sys

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "job",
        help=COMMANDS["job"].help,
        description="Scheduled monitoring jobs (spec format: pipelines/jobspec.py, examples in pipelines/examples/).",
    )
    sub = p.add_subparsers(dest="job_command", metavar="ACTION")
    sub.required = True
    run = sub.add_parser(
        "run",
        help="process the files that are new since the last run (exactly once)",
        description="Find new or changed recordings, identify them (locally or on a dask cluster), detect, and "
        "commit windows, rejects, alerts and detector state to the results store in one atomic step. A second "
        "run started while one holds the job exits at once with a message (status 1); a store that cannot be "
        "written (disk full, read-only) is status 4; a damaged store status 3 (see belt-monitor store verify).",
    )
    run.add_argument("spec", metavar="JOB.toml")
    run.add_argument("--engine", choices=("local", "dask"), help="override the spec's engine")
    run.add_argument("--scheduler", metavar="ADDRESS", help="dask scheduler address (default: a local cluster)")
    run.add_argument("--workers", type=int, metavar="N", help="workers of the local dask cluster")
    run.add_argument("--quiet", action="store_true", help="no summary on stderr")
    run.set_defaults(func=_run)


def _run(args) -> int:
    from dataclasses import replace

    from monitor.store import StoreWriteError
    from pipelines.commands.store import unwritable
    from pipelines.job import run_job
    from pipelines.jobspec import load_job_spec

    spec = load_job_spec(args.spec)
    changes = {k: v for k, v in (("engine", args.engine), ("scheduler", args.scheduler), ("workers", args.workers))
               if v is not None}
    if args.scheduler and not args.engine:
        changes["engine"] = "dask"
    spec = replace(spec, **changes)
    try:
        report = run_job(spec)
    except StoreWriteError as exc:
        return unwritable(exc)
    if not args.quiet:
        print("\n".join(report.lines()), file=sys.stderr)
    return 0
