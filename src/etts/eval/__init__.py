"""Evaluation: run specs, the results store, runners, metrics and reports."""
