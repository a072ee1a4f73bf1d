"""``make demo``: replay the bundled degumming recording with its belt's bundled baseline.

The recording (``fixtures/recordings/degumming.mcap``, twelve days, degumming from day 4) and
the baseline (``fixtures/baselines/b1.json``, learned from a simulated commissioning week)
are rebuilt by ``make fixtures``. Prints where the maintenance report is.
"""
from __future__ import annotations

import sys

from pipelines.detect import OUTPUT_NAMES, demo
from pipelines.replay import format_summary


def main(argv: list[str]) -> int:
    result = demo(argv[0] if argv else "reports/demo")
    print(format_summary(result))
    for belt_id, now in (result.summary.get("stage") or {}).get("now", {}).items():
        print(f"  belt {belt_id} now: {now['level']}" + (f" ({now['cause']})" if now["cause"] else ""))
    report = (result.out_dir / OUTPUT_NAMES["report"]).resolve()
    print(f"\nThe maintenance report is at: {report}\n(one self-contained file: open it in any browser, no network needed)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
