"""A simulated motion-capture system: the paper's VICON baseline as a swap-in for localization."""
