"""Files only: MCAP recorder, writer and reader, ROS 2 messages, depth codecs, colour images, PCD, reference
trajectories and run files. Nothing here opens a device or runs a session."""
