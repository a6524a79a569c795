"""The wire vocabulary: MAVLink message dataclasses, the codec (the only pymavlink importer), the
sans-I/O mission protocol, vehicle-state and traffic-report conversion, and mission files.

Everything here is sans-I/O except ``mission_file`` (which reads and writes files); sockets and
asyncio belong to ``companion.runtime``.
"""
