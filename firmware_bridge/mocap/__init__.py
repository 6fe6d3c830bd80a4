"""Mocap sources (libmotioncapture systems, the emulator stream) and their relay to a vehicle."""
