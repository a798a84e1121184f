"""Benchmark suites; every public module here is imported and registers its suites."""
