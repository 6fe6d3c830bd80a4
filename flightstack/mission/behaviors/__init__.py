"""One behaviour per mission state (``on_enter`` / ``update(ctx, dt_s)`` / ``on_exit``)."""
