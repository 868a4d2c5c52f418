"""Test doubles and references shared by the tests, the benchmarks and the demo; not used by the nodes.

``autopilot_peer`` (a pymavlink stand-in flight controller), ``synthetic_flight`` (analytic IMU/mocap
trajectories for the estimator), ``random_model`` (seeded random-weight detector artifacts; torch),
``windowed_detector`` (the sliding-window peer of the streaming detector; torch) and ``flight_actions``
(``run_flight`` actions; rclpy). This ``__init__`` imports none of them, so the package imports without
torch or ROS; each module imports what it needs.
"""
