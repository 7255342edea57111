"""Evaluation: measuring drivers' laps and reporting them (tables, figures, HTML pages)."""
