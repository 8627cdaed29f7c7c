# IMAGE: your own target from task.path=<file.png | file.npy> (bright / large values = material).
_target_: sandsim.tasks.Image
name: image
path: null
invert: false
margin_m: 0.02
default_sweeps: 50
