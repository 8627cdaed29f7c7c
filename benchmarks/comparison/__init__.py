"""The planners compared outside the reproduction: on the push-model world and on the simulator."""
