# LEVEL: levelling / grading (issue 13): a plane at the height that holds the observed volume.
_target_: sandsim.tasks.Level
name: level
region_m: null         # [x_min, x_max, y_min, y_max] in the table frame, m; null: the whole workspace
slope_deg: 0.0         # inclination of the plane, degrees in [0, 90)
direction_deg: 0.0     # the direction in which it rises, degrees from +x, counter-clockwise
volume_m3: ${volume_m3}  # the run's volume: a slope that drives the plane below the table is refused before the run
blade: grade           # grade: the blade's lower edge held at the plane (cut above it, fill below it); table: the paper's sweep
