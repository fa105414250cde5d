# The DEMO profile (`make demo`): the smoke profile with enough real-resolution data and training
# for the method to show, in about 10 min on 2 cores. Same rules as params_smoke.yaml (an overlay of
# params.yaml; this file's keys apply after the smoke profile's). Its numbers are a demo's, from a
# few hundred objects: the report says so beside every table.
extends: params_smoke.yaml

data:
  preset: demo                     # 640 x 480, the full-size images
  images: 100                      # scenes per sub-dataset (70 / 10 / 20 train / val / test, + novel cameras)

filter:
  min_footprint_px: 32.0           # the paper's threshold at 640 x 480

decision:
  epochs: 5
  max_samples: 3000
  input_size: 64
