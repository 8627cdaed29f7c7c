"""The levelling study: the push-model runs of bench_level.py and the simulator study's record."""
