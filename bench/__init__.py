"""Benchmarks: commands that print figures (``mentalist bench``), never tests."""
