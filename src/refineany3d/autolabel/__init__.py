"""The auto-labeler (stage `autolabel`): 2D boxes + a depth map -> 3D pseudo-labels.
depth.py reads / degrades depth maps, lift.py lifts one box, run.py labels dataset files."""
