"""crazyflie package."""
