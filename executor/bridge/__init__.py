"""`python -m executor.bridge`: the entry point; the code is in executor.bridges."""
