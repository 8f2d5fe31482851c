"""What the controller sees: sensors from the MJCF's IMU and a position sensor
(:mod:`~quadsim.sensing.sensors`), the state estimator (:mod:`~quadsim.sensing.estimator`) and the
``[sensors]`` settings (:mod:`~quadsim.sensing.settings`)."""
