# Sharp, angular grit (crushed stone chippings). Angular grains interlock: higher friction, steeper piles.
name: grit
description: sharp angular grit (crushed stone), coarse-grained
radius_m: 0.0025            # simulated particle radius r, m (real chippings 1-5 mm)
density_kg_m3: 2700         # crushed granite/basalt
packing_fraction: 0.55      # angular grains pack looser
mu_static: 0.4              # particle-particle (calibrated: lifted-cylinder pile, 38.4 / 37.3 deg on seeds 0 / 1)
mu_kinetic: 0.35
ground_mu_static: 0.6
ground_mu_kinetic: 0.5
tool_mu_static: 0.5
tool_mu_kinetic: 0.4
wall_mu_static: 0.4
wall_mu_kinetic: 0.3
shock_k: 2.5
repose_deg: [36.0, 45.0]    # physical angle of repose this file is calibrated to
repose_source: "crushed angular stone 36-45 deg (angularity raises the angle of repose): Al-Hashemi & Al-Amoudi 2018, A review on the angle of repose of granular materials, Powder Technology 330:397-417"
