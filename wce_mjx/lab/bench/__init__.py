"""Benchmarks (`make bench`): never tests. Each module measures one thing and returns rows."""
