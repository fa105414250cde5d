"""Tests of the CNN decision model (the CPU stand-in for the VLM)."""
