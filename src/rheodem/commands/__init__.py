"""CLI subcommands of the simulation engine (run, info)."""
