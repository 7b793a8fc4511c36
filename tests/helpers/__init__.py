"""Builders and paths the tests share (imported as ``helpers.<module>``: pytest puts ``tests/`` on ``sys.path``)."""
