"""Example station files (``*.toml``), parsed by the tests: package data."""
