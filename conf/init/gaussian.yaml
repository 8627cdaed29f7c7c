# Initial distribution 'gaussian' (see sandsim.tasks.inits); seeded by the run's seed.
name: gaussian
sigma_m: 0.08        # standard deviation, m
jitter_m: 0.04
