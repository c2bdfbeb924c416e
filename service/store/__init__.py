"""Persistent storage of units, runs, windows and calibration versions."""

from service.store.migrations import SCHEMA_VERSION
from service.store.store import Store, StoreError

__all__ = ["SCHEMA_VERSION", "Store", "StoreError"]
