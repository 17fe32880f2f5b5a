"""Co-simulation: the launcher that starts the four nodes (or runs them on one in-process bus)
and supervises them, and replay of a recording through a stabilizer node."""
