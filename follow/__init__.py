"""follow: make a Universal Robots arm follow a fingertip seen by a depth camera.

The engine is a library; the `follow` command line (package `cli`) is a thin adapter over it.
"""

__version__ = "0.1.0"
