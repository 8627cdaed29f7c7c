# Dry sand (default material). Coarse-grained: one 2.5 mm-radius particle stands for many grains.
name: sand
description: dry quartz sand, coarse-grained
radius_m: 0.0025            # simulated particle radius r, m (real grains 0.1-1 mm)
density_kg_m3: 2650         # quartz grain density
packing_fraction: 0.6       # bulk solid fraction of loose-poured dry sand
mu_static: 0.12             # particle-particle, Macklin et al. 2014 eqs. 23-24 (calibrated: lifted-cylinder pile, see RESULTS)
mu_kinetic: 0.09
ground_mu_static: 0.3       # against the table (0.5 / 0.4 made columns spread too little: runout prefactor 1.10 vs 1.6)
ground_mu_kinetic: 0.25
tool_mu_static: 0.4         # against the spatula (steel/plastic)
tool_mu_kinetic: 0.3
wall_mu_static: 0.3
wall_mu_kinetic: 0.2
shock_k: 2.5                # shock propagation, per particle diameter of height (sets the slope with mu)
repose_deg: [30.0, 35.0]    # physical angle of repose this file is calibrated to
repose_source: "dry sand 30-35 deg: Al-Hashemi & Al-Amoudi 2018, A review on the angle of repose of granular materials, Powder Technology 330:397-417"
