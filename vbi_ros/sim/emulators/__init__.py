"""Protocol-level device emulators for tests and demos."""
