"""File formats at the edge: MCAP recordings in and out, CSV and TOML readers, atomic files."""
