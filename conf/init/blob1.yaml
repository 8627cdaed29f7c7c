# Initial distribution 'blob1' (see sandsim.tasks.inits); seeded by the run's seed.
name: blob1
pile_radius_m: 0.1   # radius of the paraboloid pile, m
jitter_m: 0.04       # random offset of the pile centre, m
