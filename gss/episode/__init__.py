"""One episode, the same for every runner.

`spec` says what an episode is (its one description, drawn from its seed), `factory` builds a
controller from its name, `steps` holds the two halves of the tick — the stabilizer's (estimator,
controller, what it records) and the plant's — and `run` runs them in one process. The
co-simulation nodes run the same two steps over a bus (docs/design.md#one-tick). Nothing here is
imported by this package's `__init__`, so a node that needs only the description loads neither
pybullet nor the control law.
"""
