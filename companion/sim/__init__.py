"""Fast-time simulation and evaluation: the in-process closed loop, encounter sets, campaigns,
plots and the demo.

The only companion package that may import ``sim_vehicle`` (checked by ``tests/test_layers.py``).
"""
