"""Reports written for people: figures and self-contained HTML pages (formatting only).

- :mod:`monitor.reports.condition` - a belt's condition over time, as figures;
- :mod:`monitor.reports.maintenance` - the maintenance report of a replay or a store;
- :mod:`monitor.reports.paper` - the paper's checkable numbers recomputed;
- :mod:`monitor.reports.discovery` - what discovery found, before and after;
- :mod:`monitor.reports.html` - inline SVG figures, escaped tables, one page style.
"""
