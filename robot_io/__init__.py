"""robot_io package."""
