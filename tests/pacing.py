"""An episode callback that gives push-model episodes a known wall time (tests of cluster jobs)."""

import time

from sandsim.experiment.episode import EpisodeCallback


class Pace(EpisodeCallback):
    """Sleep ``sweep_s`` seconds after every sweep (after its metrics row is written); observes only."""

    def __init__(self, sweep_s: float = 0.5):
        self.sweep_s = float(sweep_s)

    def on_step(self, episode, step, sweep, current, row, info) -> None:
        time.sleep(self.sweep_s)
