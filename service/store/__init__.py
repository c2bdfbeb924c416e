"""Persistent storage of units, runs, windows and calibration versions."""

from service.store.base import StoreError
from service.store.migrations import SCHEMA_VERSION
from service.store.store import Store

__all__ = ["SCHEMA_VERSION", "Store", "StoreError"]
