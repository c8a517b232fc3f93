"""Command-line programs of exo-pin (``exo`` and its subcommands)."""
