# Initial distribution 'uniform' (see sandsim.tasks.inits); seeded by the run's seed.
name: uniform
margin_m: 0.02       # empty border along the walls, m
noise: 0.1           # relative amplitude of a seeded ripple on the layer
