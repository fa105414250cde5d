"""The downstream experiments of the `evaluate` stage (paper §5.2-5.4, App. A, "Inference
Analysis", "Oracle Study"): closed_set.py (a), autolabel.py (b), convergence.py (c), oracle.py
(d), coupled.py (closing the shift of paper App. A.2); common.py holds the shared machinery."""
