"""Recording, replay, demo, plots and the orbit_autonomy command line."""
