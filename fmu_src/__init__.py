"""pythonfmu slaves, one per FMU; built by build_fmus.py."""
