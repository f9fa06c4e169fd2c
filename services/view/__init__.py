"""A live view of a deployment for Foxglove (``rfcompass view``), and the same scene in MCAP recordings."""
