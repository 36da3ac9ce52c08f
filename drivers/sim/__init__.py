"""The simulated hardware: IMU devices the real drivers read, and the ``sim://`` backend.

The one part of ``drivers/`` that may import the solver (its devices generate their samples
with the solver's truth and sensor-error models); the rest of ``drivers/`` and ``solver/``
know nothing of each other.  The daemon reaches it through the driver registry (``sim://``,
imported by name when such a URL is opened) and :mod:`drivers.sim.control` (the
``SimControl`` interface, which imports nothing of the solver).

    control.py    SimControl: what the daemon may ask of a simulated IMU
    driver.py     the sim:// backend: a simulated device plus the real serial or CAN driver
    imu.py        SimulatedImu: the live, stateful IMU the devices emit (solver's truth chain)
    device.py     the paced device: emission clock, IMU, fault decisions
    serial_device.py, can_device.py   a pty serial device; a python-can (virtual) bus device
    faults.py     the faults a device injects and its record of every sample's fate
    socketcan.py  python-can's SocketcanBus on a socket pair (socketcan without vcan)

This file imports nothing, so importing :mod:`drivers.sim.control` stays light.
"""
