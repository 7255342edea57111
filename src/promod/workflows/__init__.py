"""Workflows that produce artifacts: demonstrations, DAgger laps, trained bundles, demo, benchmarks.

They sit above evaluation (`promod.evaluate` measures, these make things) and below the CLI,
which only parses and calls them.
"""
