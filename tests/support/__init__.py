"""Helpers shared by the tests: simulators, harnesses, builders (no tests here)."""
