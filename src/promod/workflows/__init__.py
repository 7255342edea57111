"""Workflows that produce artifacts: recorded demonstrations, DAgger laps, trained bundles, the
demo report and the benchmarks.

They sit above evaluation (`promod.evaluate` measures, these make things) and below the CLI,
which only parses and calls them.
"""
