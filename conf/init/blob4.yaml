# Initial distribution 'blob4' (see sandsim.tasks.inits); seeded by the run's seed.
name: blob4
pile_radius_m: 0.1   # piles get radius pile_radius_m * 1.2 / 2, m
jitter_m: 0.03
