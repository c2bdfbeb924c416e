"""Shipped motion profiles (``*.yaml``), part limits (``parts/``) and example station
files (``stations/``): package data, read through ``importlib.resources``."""
