# The DEMO profile (`make demo`): the smoke profile with enough real-resolution data and training
# for the method to show (target: about 10 min on 2 cores; measured 27 min under a load of 3-4).
# Same rules as params_smoke.yaml (an overlay of params.yaml; this file's keys apply after the smoke
# profile's). Its numbers are a demo's, from a few hundred objects: the summary prints only what
# that size resolves.
extends: params_smoke.yaml

data:
  preset: demo                     # 640 x 480, the full-size images
  images: 160                      # scenes per sub-dataset, 70 / 10 / 20 % train / val / test (100: DirAcc 79.4)

filter:
  min_footprint_px: 32.0           # the paper's threshold at 640 x 480

decision:
  epochs: 6
  max_samples: 3000                # all the demo has: about 2,800 train samples
  input_size: 64

experiments:
  gallery: 8                       # before / after pictures of the closed set
