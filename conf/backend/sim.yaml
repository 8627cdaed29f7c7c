# The Taichi PBD granular simulator (sandsim.world.sim): particles of ${material.name}, a kinematic spatula,
# a virtual depth camera fused into the 2 cm height map. See the README's simulator section.
_target_: sandsim.world.backends.sim.SimWorld
material: ${material}          # conf/material/<name>.yaml, chosen with material=<name>
arch: cpu                      # Taichi architecture: cpu | cuda | vulkan | auto
walls: true                    # workspace walls keep material on the table (lost_volume_m3 stays 0)
z_max_m: 0.6                   # domain height; a particle above it (or NaN) stops the run (blow-up)
initial_settle_s: 4.0          # at most this long to let the spawned distribution settle, s
pile_cache: true               # reuse a settled initial pile (bit-identical; sandsim.world.sim.pile_cache)
pile_cache_dir: null           # its folder (null: $SANDSIM_CACHE_DIR/piles or ~/.cache/sandsim/piles)
solver:
  substep_hz: 480              # substeps per second (dt = 2.08 ms)
  iterations: 4                # Jacobi contact iterations per substep
  prestab_iterations: 1        # pre-stabilisation iterations per substep
  overlap_passes: 3            # passes bounding overlaps beyond 1 % of d after friction (with 2, single pairs slept 2 % overlapped)
  skin_radii: 0.5              # neighbour-list margin, particle radii
  speed_cap_mps: 1.0           # contact corrections may not speed a particle beyond max(v_pred, cap)
  damping_per_s: 0.0           # extra velocity damping of particles in contact, 1/s (0: PBD inelasticity and friction only)
  sleep_speed_mps: 0.003       # a particle slower than this ...
  sleep_substeps: 24           # ... for this many substeps sleeps
  wake_speed_mps: 0.05         # a touching neighbour faster than this wakes it
  tool_wake_m: 0.02            # nothing sleeps this close to the moving spatula, m
  sleeping: true
spatula:
  thickness_m: 0.005           # blade thickness along the sweep (width comes from the planner's sweep: 0.07 m)
  height_m: 0.12
  speed_mps: 0.25              # along the sweep
  vertical_speed_mps: 0.4      # lowering and lifting
  clearance_m: 0.0005          # blade edge above the table while sweeping
  approach_m: 0.0
  lift_height_m: 0.01          # travel height above the tallest grain
  settle_s: 0.4                # at most this long to let material settle after a sweep
  wall_clearance_m: 0.002      # closest the blade comes to a wall beside or behind it, m (null: 2 particle
                               # diameters, 1 cm, as before issue 25; validated: python -m sandsim.validate)
  wall_face_clearance_m: null  # ... to a wall its face drives at (a pushed heap needs room), m (null: 2 diameters)
camera:
  height_m: 0.8                # above the table centre, looking down
  width_px: 320
  height_px: 320               # 1.9 mm pixels at the table (the map has 2 cm cells)
  noise_m: 0.0005              # Gaussian depth noise, m (0: none)
  frames: 1                    # depth frames fused per observation
  seed: 0
