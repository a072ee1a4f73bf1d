"""Identification: windows of whole periods, quality gates, per-window identification, lab tests."""
