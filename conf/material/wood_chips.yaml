# Wood chips: light, flat, rough particles that interlock; coarse-grained as spheres with high friction.
name: wood_chips
description: wood chips (garden mulch), coarse-grained as spheres
radius_m: 0.0025            # simulated particle radius r, m (real chips 5-25 mm long, flat)
density_kg_m3: 500          # wood
packing_fraction: 0.45      # flat chips pack loosely
mu_static: 0.5              # particle-particle (calibrated: lifted-cylinder pile, 43.8 / 40.1 deg on seeds 0 / 1)
mu_kinetic: 0.4
ground_mu_static: 0.7
ground_mu_kinetic: 0.6
tool_mu_static: 0.5
tool_mu_kinetic: 0.4
wall_mu_static: 0.5
wall_mu_kinetic: 0.4
shock_k: 3.0
repose_deg: [40.0, 50.0]    # physical angle of repose this file is calibrated to
repose_source: "wood chips 40-50 deg: Al-Hashemi & Al-Amoudi 2018, A review on the angle of repose of granular materials, Powder Technology 330:397-417 (biomass and wood chips rest steeply)"
