"""symoflow_sim: the MuJoCo sidecar that stands in for the robot's hardware.

It emulates the robot's Dynamixel protocol 2.0 bus (X-series servos, `servo.py`, framing in
`protocol.py`) on a pseudo-terminal, drives the MuJoCo model's position actuators from the goal
positions and reads present position / velocity / current back (`robot.py`), and writes a JSON
report of the run (`sidecar.py`). Run `python -m symoflow_sim --help` from `sim/`.
"""
