"""Episodes as data: the recordings a run leaves, the transitions learning reads from them, and
the LeRobot-format datasets built from them (docs/recordings.md)."""
