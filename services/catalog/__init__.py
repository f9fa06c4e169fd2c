"""Tag layouts of robots and parts, and grippers, in an embedded SQLite file."""
