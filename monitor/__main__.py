"""``python -m monitor``: the same as the ``belt-monitor`` console script."""
import sys

from .cli import main

sys.exit(main())
