# @package _global_
# The letter H of the paper's hardware experiments (letters are always centred: the nominal target).
defaults:
  - /task: letter

task:
  letter: H
