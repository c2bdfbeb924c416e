"""Shipped part limits (``<PART>.yaml``): package data."""
