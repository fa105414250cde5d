"""DVC stage entry points: `python -m stages.<name>`; each parses params + paths and calls the library."""
