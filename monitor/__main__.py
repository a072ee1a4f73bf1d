"""``python -m monitor``: the same as the ``belt-monitor`` console script.

The command line lives with the wiring (:mod:`pipelines.cli`); it is found through the
installed entry point, so that the core package never imports the layer above it.
"""
import sys
from importlib.metadata import entry_points

(script,) = entry_points(group="console_scripts", name="belt-monitor")
sys.exit(script.load()())
