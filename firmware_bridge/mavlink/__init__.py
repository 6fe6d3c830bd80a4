"""mavlink package."""
