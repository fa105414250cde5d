"""Prefect flows: orchestrate the same library functions as the DVC stages (retries, fan-out,
schedules). Flows never compute anything themselves.

Importing the package sets the quiet, self-contained Prefect / Dask environment defaults first
(PREFECT_HOME under runs/, analytics off, logging level WARNING; see flows/_prefect_env.py)."""

from . import _prefect_env

_prefect_env.configure()
