"""Data curation stages (paper App. "Data Curation Details"): geometric filter, VLM-based
semantic filter, depth perturbation and chain-of-thought captions."""
