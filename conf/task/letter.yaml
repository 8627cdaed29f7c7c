# LETTER: a capital letter A-Z (task.letter=E), drawn with the built-in 5x7 bitmap font.
_target_: sandsim.tasks.Letter
name: letter_${.letter}
letter: E
size_m: 0.4          # letter height, m
margin_m: 0.02
default_sweeps: 50   # the paper's budget for letters
