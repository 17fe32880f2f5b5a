"""Studies over many seeded episodes: evaluation and verification (Table 8), data generation,
fall diagnosis and stability windows, the ranking and mapping checks of the learner, and the
process pool (or Ray cluster) that runs the episodes. Offline; nothing at run time imports them."""
