"""A protocol-faithful fake Universal Robots controller for tests (run it with ``python -m tests.fake_ur``)."""
