"""The turncal station service, in layers; a layer imports only from the layers before it.

- ``calibration``: the mathematics, pure functions over numpy arrays (kinematics,
  time alignment, window reduction, the solver, residuals, report units, exports).
- ``plans``: what a run is asked to do (station file, motion profiles, the plan
  check, part limits) and where profiles and parts are found.
- ``store``: the database (units, runs, windows, calibration versions, keys, audit).
- ``station``: the machinery on the table (driver connections, IMU streams, the
  sequencer, the runner, the engine of the service, the table hold, events).
- ``reports``: lot reports from the store.
- ``sim``: the simulated bench's entry points (``turncal sim``, the demo, a simulated lot).
- ``api``: the REST API over the engine and the store; ``serve`` and ``cli`` at the top.

``turncal.drivers`` (hardware) imports nothing from here.
"""
