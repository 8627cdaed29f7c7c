# The paper's forward push model applied to the height map: the fast world for tests.
_target_: sandsim.world.backends.push_model.PushModelWorld
keep_lateral: true   # pushed cells keep their lateral offset (true) or all end at X_end
max_height_m: 0.6   # the initial piles may be at most this high (m); a larger volume_m3 is refused
