# DIFF-MAP baseline: start ~ excess map, end ~ lack map (Sec. IV-C, after Jud et al. 2017).
_target_: planners.DiffMapPlanner
name: diff_map
width_m: 0.07
delta_min_m: null
