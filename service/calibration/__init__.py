"""The calibration mathematics: pure functions over numpy arrays, no I/O.

Kinematic references (``kinematics``), the two clocks put on one (``timing``),
a window reduced to means and references (``windows``), the least-squares
solver (``solver``, ``calibrate``), residuals, report units and exports.
"""
