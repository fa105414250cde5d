"""Prefect flows: orchestrate the same library functions as the DVC stages (retries, fan-out,
schedules). Flows never compute anything themselves."""
