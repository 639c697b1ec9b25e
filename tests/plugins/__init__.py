"""Plug-ins that exist only for tests/test_plugins.py: one new file each, registered by the
lines in :mod:`tests.plugins.registration` (what a developer would add to the registry)."""
