"""A run's policy: loaded as a controller (``load``), exported to a numpy file (``export``)."""
