"""The downstream experiments of the `evaluate` stage (paper §5.2-5.4, App. A, "Inference
Analysis", "Oracle Study"): closed_set.py (a), autolabel.py (b), convergence.py (c), oracle.py
(d), coupled.py (closing the shift of paper App. A.2); refine3d.py, the Refine3D benchmark
(paper §5.1: every backend on perturbed GT boxes); common.py holds the shared machinery."""
