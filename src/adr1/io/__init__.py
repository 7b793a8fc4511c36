"""File helpers every stage shares: atomic writes, deterministic pickle-free ``.npz`` archives, JSON objects."""
