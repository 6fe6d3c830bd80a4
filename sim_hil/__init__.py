"""sim_hil package."""
