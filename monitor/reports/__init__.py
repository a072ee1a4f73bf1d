"""Reports written for people: figures and self-contained HTML pages (formatting only).

- :mod:`monitor.reports.condition` - a belt's condition over time, as figures;
- :mod:`monitor.reports.maintenance` - the maintenance report of a replay or a store: verdict first, provenance last;
- :mod:`monitor.reports.reasons` - every reject reason in plain words, and what it means for the belt;
- :mod:`monitor.reports.paper` - the paper's checkable numbers recomputed;
- :mod:`monitor.reports.discovery` - what discovery found, before and after;
- :mod:`monitor.reports.svgchart` - charts as inline SVG (time or numeric x axes, linear or log);
- :mod:`monitor.reports.html` - one page style (desktop and phone), tables, matplotlib figures as inline SVG.

What each report shows and how it is tested (in a browser too): ``docs/reports.md``.
"""
