"""The pybullet ground-rover simulation that plays the vehicle and its obstacle sensor.

Modules: :mod:`.scenario` ([world] schema), :mod:`.obstacles` (reciprocating kinematics,
pure), :mod:`.rover` (unicycle kinematics, pure), :mod:`.vehicle` (ArduPilot / AgileX
behaviour over typed messages, pure), :mod:`.autopilot` (the vehicle end of a link:
ArduPilot Rover's MAVLink, emulated), :mod:`.world` (pybullet world, contacts),
:mod:`.lidar`, :mod:`.report` (ground truth), :mod:`.loop` (the one sim clock, pacing,
lockstep), :mod:`.memlink` (an in-process Link pair), :mod:`.rerun_log`, :mod:`.cli`.
pybullet is imported only by :mod:`.world` and :mod:`.lidar`; rerun only by
:mod:`.rerun_log`.
"""
