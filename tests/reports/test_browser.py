"""The reports in a real browser: Debian's chromium driven by Playwright.

Each kind of report is generated once per session by the real command line (``belt-monitor
replay``, ``reproduce-paper``, ``discover``; ``job run`` then ``report STORE --out DIR`` for the
fleet page), then opened at 1366 x 768 and at 420 px wide:

- it loads offline (every request that is not a ``file:`` URL is blocked, and none is made)
  with no console error;
- the verdict (``.verdict .headline`` and ``.verdict .action``; the belt's ``h2`` if a report
  has no verdict block; on the fleet page its summary and the belts to look at first) or, for
  the paper and discovery reports, the title and the first section are on the first 1366 x 768
  screen;
- the page never scrolls sideways, at either width;
- no element sticks out of its container (an element of an SVG out of its ``<svg>``, any
  other element out of its parent unless the parent scrolls sideways by design);
- full-page screenshots at both widths go to ``reports/screenshots/<kind>-<width>.png``, with
  ``reports/screenshots/summary.json`` saying which headline element each page was checked by.

Without chromium (``/usr/bin/chromium`` or ``chromium`` on the PATH) these tests skip, saying
so; CI installs it (``.ci/run``). Playwright's own browser download is never used.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import BASELINE_B1, DMA_SWEEP, RECORDINGS, REPO

CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium")) if p and os.access(p, os.X_OK)), None)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="browser tests need chromium (/usr/bin/chromium or chromium on the PATH); "
                             "install it with `apt-get install chromium` (.ci/run does)")

SCREENSHOTS = REPO / "reports" / "screenshots"
DESKTOP, PHONE = {"width": 1366, "height": 768}, {"width": 420, "height": 900}

#: kind -> (command line after ``belt-monitor``, with {out} for the output directory; report kind)
KINDS = {
    "replay-baseline": (["replay", str(RECORDINGS / "degumming.mcap"), "--baseline", str(BASELINE_B1), "--out", "{out}"],
                        "maintenance"),
    "replay-no-baseline": (["replay", str(RECORDINGS / "degumming.mcap"), "--out", "{out}"], "maintenance"),
    "replay-short": (["replay", str(RECORDINGS / "sensor_fault.mcap"), "--out", "{out}"], "maintenance"),
    "replay-truncated": (["replay", str(RECORDINGS / "truncated.mcap"), "--out", "{out}"], "maintenance"),
    "paper": (["reproduce-paper", "--out", "{out}"], "paper"),
    "discovery": (["discover", str(DMA_SWEEP), "--out", "{out}"], "discovery"),
    "discovery-recording": (["discover", str(RECORDINGS / "healthy.mcap"), "--out", "{out}"], "discovery"),
    # a lab CSV of a Stribeck friction (written by the independent generator): a refined step
    "discovery-refined": (["discover", "{lab_csv}", "--out", "{out}"], "discovery"),
    "fleet": (["report", "{store}", "--out", "{out}"], "fleet"),
}
#: The page each report kind writes in its output directory (default ``report.html``).
PAGES = {"fleet": "index.html"}

#: Checked by script in the page: every element against its container (see the module docstring).
OVERFLOW_JS = """() => {
  const name = el => {
    let s = el.tagName.toLowerCase();
    if (el.id) s += '#' + el.id;
    const c = el.getAttribute('class');
    if (c) s += '.' + c.trim().split(/\\s+/).join('.');
    return s;
  };
  const path = el => {
    const parts = [];
    for (let e = el; e && e.nodeType === 1 && parts.length < 5; e = e.parentElement) parts.unshift(name(e));
    return parts.join(' > ');
  };
  const scrolls = el => ['auto', 'scroll'].includes(getComputedStyle(el).overflowX);
  const bad = [];
  for (const el of document.body.querySelectorAll('*')) {
    if (el.closest('clipPath, defs, title, mask, marker, pattern, symbol')) continue;
    const r = el.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;
    let box, what;
    if (el instanceof SVGElement && el.ownerSVGElement) {
      box = el.ownerSVGElement.getBoundingClientRect(); what = 'its <svg>';
    } else {
      const parent = el.parentElement;
      if (!parent || scrolls(parent)) continue;
      box = parent.getBoundingClientRect(); what = 'its parent ' + name(parent);
    }
    if (r.right > box.right + 1 || r.left < box.left - 1) {
      const text = (el.textContent || '').trim().replace(/\\s+/g, ' ').slice(0, 50);
      bad.push(`${path(el)} "${text}" spans x ${r.left.toFixed(1)}..${r.right.toFixed(1)}, ` +
               `outside ${what} at ${box.left.toFixed(1)}..${box.right.toFixed(1)}`);
    }
  }
  return bad;
}"""


def _belt_monitor() -> list[str]:
    script = Path(sys.executable).with_name("belt-monitor")
    return [str(script)] if script.exists() else [sys.executable, "-m", "monitor"]


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """kind -> path of its report.html, each generated on first use by the real command line."""
    root = tmp_path_factory.mktemp("browser-reports")
    cache = {}

    def run(args: list[str]) -> None:
        done = subprocess.run(_belt_monitor() + ["--debug"] + args, cwd=REPO, capture_output=True, text=True,
                              timeout=600, check=False)
        assert done.returncode == 0, f"belt-monitor {' '.join(args)} failed:\n{done.stderr[-3000:]}"

    def get(kind: str) -> Path:
        if kind not in cache:
            out = root / kind
            args = KINDS[kind][0]
            if "{store}" in args:  # a job's results store: the fleet of tests/pipelines/test_fleet.py
                from tests.pipelines.test_fleet import write_fleet_job

                spec = write_fleet_job(root / f"{kind}-job")
                run(["job", "run", str(spec), "--quiet"])
                args = [a.replace("{store}", str(spec.parent / "store")) for a in args]
            if "{lab_csv}" in args:
                csv = root / f"{kind}.csv"
                _write_lab_csv(csv)
                args = [a.replace("{lab_csv}", str(csv)) for a in args]
            run([a.replace("{out}", str(out)) for a in args])
            cache[kind] = out / PAGES.get(kind, "report.html")
        return cache[kind]

    return get


def _write_lab_csv(path: Path) -> None:
    """A lab recording of a Stribeck friction (a form the library's ``F_c sign(v)`` leaves part of)."""
    import pandas as pd

    from monitor.datasets.out_of_family import simulate_out_of_family

    record = simulate_out_of_family("coulomb_friction", "stribeck", 12.0, seed=7025).record
    pd.concat([pd.DataFrame({"time_s": r.t_s, "displacement_mm": r.displacement_mm, "tension_N": r.force_N,
                             "temperature_C": r.temperature_C, "run": r.run_id}) for r in record.runs]).to_csv(
        path, index=False, float_format="%.6f")


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-dev-shm-usage"])
        yield b
        b.close()


@pytest.fixture(scope="session")
def summary():
    entries = {}
    yield entries
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / "summary.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    path.write_text(json.dumps(old | entries, indent=2, sort_keys=True) + "\n")


def _open(browser, path: Path, viewport: dict):
    """A page showing ``path`` offline; returns the page, the blocked requests and the console errors."""
    context = browser.new_context(viewport=viewport, device_scale_factor=1)
    blocked, errors = [], []

    def route(r):
        if r.request.url.startswith("file:"):
            r.continue_()
        else:
            blocked.append(r.request.url)
            r.abort()

    context.route("**/*", route)
    page = context.new_page()
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri(), wait_until="load")
    return page, blocked, errors


def _headline_selectors(kind: str) -> list[tuple[str, str]]:
    """(label, CSS selector) of what must be on the first screen, best first."""
    if KINDS[kind][1] == "maintenance":
        return [("verdict", ".verdict .headline"), ("verdict", ".verdict .action")]
    if KINDS[kind][1] == "fleet":
        return [("summary", ".verdict .headline"), ("belts to look at first", ".verdict .action")]
    return [("title", "h1"), ("first section", "h2")]


def _in_first_screen(page, selector: str) -> tuple[bool, dict | None, str]:
    element = page.locator(selector).first
    if element.count() == 0:
        return False, None, ""
    box = element.bounding_box()
    inside = (box is not None and box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= DESKTOP["width"]
              and box["y"] + box["height"] <= DESKTOP["height"])
    return inside, box, element.inner_text().strip()


@pytest.mark.parametrize("kind", list(KINDS))
def test_report_in_the_browser(kind, generated, browser, summary):
    path = generated(kind)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page, blocked, errors = _open(browser, path, DESKTOP)
    try:
        assert not blocked, f"{kind}: the page asked for {blocked}"
        assert not errors, f"{kind}: console errors {errors}"
        checked = []
        selectors = _headline_selectors(kind)
        if KINDS[kind][1] == "maintenance" and page.locator(".verdict .headline").count() == 0:
            selectors = [("belt heading (no verdict block)", "section.belt h2, h2")]
        for label, selector in selectors:
            inside, box, text = _in_first_screen(page, selector)
            assert box is not None, f"{kind}: no {selector} on the page"
            assert inside, f"{kind}: {selector} ({text!r}) at {box} is not on the first 1366x768 screen"
            checked.append({"what": label, "selector": selector, "text": text[:160]})
        source = page.locator(".verdict").first.get_attribute("data-source") if page.locator(".verdict").count() else None
        if kind == "discovery-refined":  # the path shows the form kept, as the person reads it
            steps = page.locator("table", has=page.locator("th", has_text="form")).first.inner_text()
            assert "refined\tcoulomb_friction\tsign(v) m(|v|)" in steps, steps
            chart = page.locator("figure.chart", has=page.locator("figcaption", has_text="Friction against speed"))
            assert chart.count() == 1 and chart.locator("svg").first.bounding_box()["height"] > 100
        summary[kind] = {"report": str(path.name), "first_screen": checked, "verdict_source": source}
        _layout_holds(page, kind, DESKTOP["width"])
        page.screenshot(path=str(SCREENSHOTS / f"{kind}-1366.png"), full_page=True)
    finally:
        page.context.close()
    page, blocked, errors = _open(browser, path, PHONE)
    try:
        assert not blocked and not errors, f"{kind} at 420 px: requests {blocked}, console errors {errors}"
        _layout_holds(page, kind, PHONE["width"])
        page.screenshot(path=str(SCREENSHOTS / f"{kind}-420.png"), full_page=True)
    finally:
        page.context.close()


def test_fleet_page_links_open_each_belt_report(generated, browser):
    """Every belt of the fleet page links to its report, whatever its id (``b 3#x`` needs encoding)."""
    path = generated("fleet")
    page, blocked, errors = _open(browser, path, DESKTOP)
    try:
        links = page.locator("table.fleet a")
        belts = links.all_inner_texts()
        assert sorted(belts) == ["b 3#x", "b1", "b2"]
        assert page.locator("table.fleet .stale").count() == len(belts)  # recorded in 2024: all stale now
        for i, belt in enumerate(belts):
            links.nth(i).click()
            page.wait_for_load_state("load")
            assert page.locator("h1").inner_text() == f"Belt {belt}: condition report"
            assert page.locator(".verdict .headline").first.is_visible()
            page.locator("p.back a").click()  # the belt page leads back to the fleet page
            page.wait_for_load_state("load")
            assert page.locator("h1").inner_text() == "Fleet condition"
        assert not blocked and not errors, (blocked, errors)
    finally:
        page.context.close()


def _layout_holds(page, kind: str, width: int) -> None:
    scroll, client = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert scroll <= client, f"{kind} at {width} px: the page scrolls sideways ({scroll} > {client} px)"
    bad = page.evaluate(OVERFLOW_JS)
    assert not bad, f"{kind} at {width} px: {len(bad)} element(s) overflow their container:\n" + "\n".join(bad[:15])


def test_the_overflow_check_finds_what_sticks_out(browser, tmp_path):
    """The check above is not vacuous: a wide block, an unwrapped line and an SVG label past its edge are caught."""
    from monitor.reports.html import html_page

    body = ("<div style='width:300px'><div style='width:500px' id='wide'>x</div></div>"
            "<p style='width:200px;white-space:nowrap'><span id='line'>" + "a line that never wraps " * 4 + "</span></p>"
            "<svg viewBox='0 0 100 20' width='100' height='20'><text id='label' x='90' y='15'>far too long</text></svg>"
            "<div class='table-wrap' style='width:100px'><table><tr><td>" + "z " * 80 + "</td></tr></table></div>")
    path = tmp_path / "bad.html"
    path.write_text(html_page("bad", body))
    page, blocked, errors = _open(browser, path, PHONE)
    try:
        assert not blocked and not errors, (blocked, errors)
        bad = page.evaluate(OVERFLOW_JS)
        for culprit in ("div#wide", "span#line", "text#label"):
            assert any(culprit in b for b in bad), (culprit, bad)
        assert not any("table" in b or "td" in b for b in bad), bad  # a table scrolling in its container is fine
    finally:
        page.context.close()
