"""Wiring of the monitor's parts into jobs (no physics here).

:mod:`pipelines.commands` holds one module per ``belt-monitor`` subcommand.
"""
