"""Scheduled jobs (flows/autolabel.py): the inbox auto-labeling job's ledger (ledger.py) and its
per-image work (inbox.py: sidecar -> one-image Omni3D dataset -> auto-label -> refine -> outbox)."""
