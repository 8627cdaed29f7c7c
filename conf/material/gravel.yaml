# Rounded (river) gravel. Coarse-grained like sand: the simulated particle shares sand's radius, so one
# particle stands for part of a real 4-16 mm pebble; the calibration targets the bulk slope, not the grain.
name: gravel
description: rounded river gravel (pea gravel), coarse-grained
radius_m: 0.0025            # simulated particle radius r, m (real pebbles 2-8 mm radius)
density_kg_m3: 2650         # quartz/granite grain density
packing_fraction: 0.62      # rounded grains pack slightly denser than sand
mu_static: 0.1              # particle-particle (calibrated: lifted-cylinder pile, see RESULTS)
mu_kinetic: 0.07
ground_mu_static: 0.4
ground_mu_kinetic: 0.3
tool_mu_static: 0.3
tool_mu_kinetic: 0.25
wall_mu_static: 0.3
wall_mu_kinetic: 0.2
shock_k: 1.5                # weaker shock propagation: rounded grains roll and settle flatter
repose_deg: [25.0, 32.0]    # physical angle of repose this file is calibrated to
repose_source: "rounded gravel 25-32 deg (rounded, smooth grains rest flatter than angular ones): Al-Hashemi & Al-Amoudi 2018, A review on the angle of repose of granular materials, Powder Technology 330:397-417"
