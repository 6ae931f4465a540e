"""The vehicle's MAVLink 2 endpoint: a PX4-compatible quadcopter for QGroundControl, MAVSDK, MAVProxy.

``endpoint`` (the core: bytes in, services, bytes out; no I/O), ``identity`` (PX4's encodings),
``frames`` (units and frames at the edge), ``health`` (SYS_STATUS bits), ``services/`` (one per
protocol), ``transport`` (sockets and serial), ``state`` (the vehicle as the bus tells it),
``server`` (all of it wired to one vehicle's bus and command interface).
"""
