"""From raw reader reads to sweeps: per tag, antenna positions and complex channel samples."""
