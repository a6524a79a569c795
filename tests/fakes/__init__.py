"""Test doubles shared across the suite, imported as ``tests.fakes.<module>``.

- ``autopilot``: a scripted, sans-I/O autopilot mission peer (``FakeAutopilot``) and ``Pump``,
  which drives a transfer against it on a scripted clock.
- ``vehicle``: ``FakeVehicle``, that autopilot behind a real UDP socket, for service tests.
- ``service``: start the real companion service against a fake vehicle.
- ``sim_process``: start ``sim-vehicle`` as a process on a loopback port chosen at run time.
- ``gcs``: a plain-pymavlink ground station.
- ``link``: a lossy UDP relay and a sim process wrapper for link tests.
- ``fuzz`` / ``relay``: datagram mutation and a fuzzing relay.
"""
