"""Running experiments: one episode, multiruns, checkpoints and their records.

* :mod:`~sandsim.experiment.episode`: build the world, task and planner from a config and run one episode
  (observe, plan, sweep, measure), writing ``metrics.csv``, ``summary.json`` and ``steps.jsonl`` as it goes.
* :mod:`~sandsim.experiment.orchestration`: a Hydra job and multirun (resume of finished runs, the tally).
* :mod:`~sandsim.experiment.checkpoint`: the episode's state after every sweep, resumed bit-identical.
* :mod:`~sandsim.experiment.config_compare`: which part of a config decides a result (resume, reports).
* :mod:`~sandsim.experiment.limits`: the grid's size and memory checked before a run.
* :mod:`~sandsim.experiment.cli_checks`: the one-line errors of bad settings (exit 2).
* :mod:`~sandsim.experiment.rerun_log`: the Rerun recording of an episode.

It stands on :mod:`sandsim.world` and :mod:`sandsim.tasks`; the commands (``python -m sandsim``,
:mod:`sandsim.report`, :mod:`sandsim.dataset`) and :mod:`sandsim.envs` stand on it.
"""
