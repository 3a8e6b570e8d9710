"""The live session: capture, perception and run logging in this process, the real-time control loop in its own
process (shared memory between them), and the OS real-time settings."""
