"""Subcommands of the `mmhri` CLI, one module per layer (radar, sim, data, demo)."""
