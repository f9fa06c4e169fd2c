"""Motion guard at the robot: commands of the active task only, no replays, a safety envelope, e-stop and dead man."""
