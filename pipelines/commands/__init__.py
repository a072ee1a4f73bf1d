"""One module per ``belt-monitor`` subcommand, each defining ``register(subparsers)``."""
