"""The pure core: geometry, tracking, detection, manoeuvre rules, mission splicing, the decision core.

Nothing in this package does I/O: no sockets, no asyncio, no pymavlink, no wall clock. Every
function that depends on time takes ``now`` (seconds). The import rules are checked by
``tests/test_layers.py``.
"""
