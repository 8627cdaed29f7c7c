# Initial distribution 'blob2' (see sandsim.tasks.inits); seeded by the run's seed.
name: blob2
pile_radius_m: 0.1   # piles get radius pile_radius_m * 1.2 / sqrt(2), m
jitter_m: 0.04
