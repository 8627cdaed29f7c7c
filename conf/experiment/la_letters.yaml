# @package _global_
# Issue 12: LOOKAHEAD against shipped OURS on the letters E T H A S L from blob1, 50 sweeps, seeds 0-1: 24 runs.
defaults:
  - /task: letter
  - override /init: blob1

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_la_letters
    subdir: ${hydra.job.num}_letter_${task.letter}_${planner.name}_s${seed}
  sweeper:
    params:
      task.letter: E,T,H,A,S,L
      seed: range(2)
      planner: lookahead,ours
