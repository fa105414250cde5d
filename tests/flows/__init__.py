"""Orchestration tests: flows/, the autolabel job, the smoke profile, DVC locking."""
