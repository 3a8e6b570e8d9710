"""Benchmarks: `python -m bench [NAME ...]` (or `make bench`) runs each module's ``main()``."""
