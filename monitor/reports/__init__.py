"""Reports written for people: the maintenance report of detection (:mod:`.maintenance`)."""
from monitor.reports.maintenance import render_maintenance_report, write_maintenance_report

__all__ = ["render_maintenance_report", "write_maintenance_report"]
