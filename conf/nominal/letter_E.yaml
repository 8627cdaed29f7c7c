# @package _global_
# The letter E of the paper's hardware experiments (letters are always centred: the nominal target).
defaults:
  - /task: letter

task:
  letter: E
