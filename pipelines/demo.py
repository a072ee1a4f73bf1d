"""``make demo``: replay the bundled degumming recording with its belt's bundled baseline.

The recording (``fixtures/recordings/degumming.mcap``, twelve days, degumming from day 4) and
the baseline (``fixtures/baselines/b1.json``, learned from a simulated commissioning week)
are rebuilt by ``make fixtures``. The demo is exactly ``belt-monitor replay degumming.mcap
--out DIR --baseline b1.json`` (its summary goes to stderr); then it prints each belt's level
now and where the maintenance report is.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from pipelines.cli import main as belt_monitor
from pipelines.outputs import DETECTION_OUTPUTS

_FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
#: The bundled demonstration: a degumming recording and its belt's commissioning baseline.
DEMO = {
    "recording": _FIXTURES / "recordings" / "degumming.mcap",
    "baseline": _FIXTURES / "baselines" / "b1.json",
}


def main(argv: list[str]) -> int:
    """``python -m pipelines.demo [OUT_DIR]`` (default ``reports/demo``); return the exit status."""
    out_dir = Path(argv[0] if argv else "reports/demo")
    status = belt_monitor(["replay", str(DEMO["recording"]), "--out", str(out_dir), "--baseline", str(DEMO["baseline"])])
    if status != 0:
        return status
    summary = json.loads((out_dir / "summary.json").read_text(encoding="utf-8"))
    for belt_id, now in (summary.get("stage") or {}).get("now", {}).items():
        print(f"  belt {belt_id} now: {now['level']}" + (f" ({now['cause']})" if now["cause"] else ""))
    report = (out_dir / DETECTION_OUTPUTS["report"]).resolve()
    print(f"\nThe maintenance report is at: {report}\n(one self-contained file: open it in any browser, no network needed)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
