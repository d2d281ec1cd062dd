"""Subcommands of the reflectance6d CLI, one module each."""
