"""The shipped CiA 402 drive EDS file: package data."""
