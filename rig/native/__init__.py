"""The project's C, built and loaded from Python: the C twin through ctypes (`twin`)."""
