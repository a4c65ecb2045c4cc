"""Helpers of the test suite (no tests here): live-graph nodes, the tiny training model,
the linters' targets and the loader of ``scripts/`` files."""
