"""The machinery on the table: driver connections, IMU streams, sequencer, runner, engine.

``runner`` carries out one run for the command line and the service alike;
``engine`` is the service's: one run at a time in a background task, with its
live state, the table hold between runs, events and metrics.
"""
