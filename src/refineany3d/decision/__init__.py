"""The small CNN decision model: the paper's lightweight discriminative action classifier and
the CPU stand-in for the VLM (model), its training data rendered on the fly from the
perturbation samples (data), training (train: stage `train_decision`) and ONNX export
(export: stage `export`). The refinement backends that run it live in refine.backends.cnn."""
