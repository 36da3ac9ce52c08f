"""The simulated hardware: IMU devices the real drivers read, and the ``sim://`` backend.

The one part of ``drivers/`` that may import the solver (its devices generate their samples
with the solver's truth and sensor-error models); the rest of ``drivers/`` and ``solver/``
know nothing of each other.  The daemon reaches it through the driver registry (``sim://``,
imported by name when such a URL is opened) and :mod:`drivers.sim.control` (the
``SimControl`` interface, which imports nothing of the solver).

    control.py    SimControl: what the daemon may ask of a simulated IMU
    driver.py     the sim:// backend: a simulated device plus the real serial or CAN driver
    device.py     the simulated devices: a pty serial device and a virtual-bus CAN device
    socketcan.py  python-can's SocketcanBus on a socket pair (socketcan without vcan)

This file imports nothing, so importing :mod:`drivers.sim.control` stays light.
"""
