"""Persistent storage of units, runs, windows and calibration versions."""

from turncal.service.store.base import StoreError
from turncal.service.store.migrations import SCHEMA_VERSION
from turncal.service.store.store import Store

__all__ = ["SCHEMA_VERSION", "Store", "StoreError"]
