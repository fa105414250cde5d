"""The small monocular 3D detector (stages `detect`, `retrain`): see model.py for the network,
encoding.py for the box parameterisation, train.py and predict.py for the two entry points."""
