"""The example CAN IMU's DBC file: package data."""
