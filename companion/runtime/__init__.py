"""The asyncio edge: transports, the message bus, the vehicle link, the state file and the service.

This is the only companion package (with ``companion.cli``) that touches sockets, signals or the
event loop's clock; it drives the pure parts in ``companion.core`` and ``companion.mavlink``.
"""
