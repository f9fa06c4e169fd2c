"""The simulated world: room, tagged bodies, RF channel, reader robot and robot kinematics."""
